//! `Dataset`: a stored dataset (Parquet shards or SQLite, ours or SoccerDiffusion's), opened
//! once and shared by the windows served from it.

use std::path::PathBuf;
use std::sync::Arc;

use pyo3::prelude::*;
use soccerdata::store;

use crate::{error, same_process, to_python};

/// A dataset on disk: a Parquet directory or a SQLite file (ours or SoccerDiffusion's).
#[pyclass(frozen, module = "soccerdata._soccerdata")]
pub struct Dataset {
    pub(crate) inner: Arc<store::Dataset>,
    pub(crate) pid: u32,
}

#[pymethods]
impl Dataset {
    #[new]
    fn new(py: Python<'_>, path: PathBuf) -> PyResult<Self> {
        let inner = py.detach(|| store::Dataset::open(&path)).map_err(error)?;
        Ok(Dataset {
            inner: Arc::new(inner),
            pid: std::process::id(),
        })
    }

    #[getter]
    fn path(&self) -> PathBuf {
        self.inner.path().to_path_buf()
    }

    /// `"parquet"` or `"sqlite"`.
    #[getter]
    fn format(&self) -> &'static str {
        match self.inner.format() {
            store::Format::Parquet => "parquet",
            store::Format::Sqlite => "sqlite",
        }
    }

    fn __len__(&self) -> usize {
        self.inner.recordings().len()
    }

    fn __repr__(&self) -> String {
        format!(
            "soccerdata.Dataset({:?}: {} recordings, {})",
            self.inner.path().display().to_string(),
            self.inner.recordings().len(),
            self.format()
        )
    }

    /// The recordings: their metadata (name, team, robot, location, topics, import report),
    /// `ticks` (50 Hz), `frames` (kept camera frames) and `duration_s`.
    #[getter]
    fn recordings<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        same_process(self.pid, "Dataset")?;
        let mut rows = Vec::new();
        for r in self.inner.recordings() {
            let mut v = serde_json::to_value(&r.meta).map_err(error)?;
            v["ticks"] = r.ticks.len().into();
            v["frames"] = r.frame_times_ns.len().into();
            v["duration_s"] = (r.ticks.len() as f64 / soccerdata::recording::TICK_HZ).into();
            rows.push(v);
        }
        to_python(py, &rows)
    }

    /// `soccerdata stats --json` of this dataset: the paper's Table 1, by team, by event and
    /// per recording.
    fn stats<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        same_process(self.pid, "Dataset")?;
        let ds = self.inner.clone();
        let stats = py.detach(|| soccerdata::tools::stats(&ds));
        to_python(py, &stats)
    }
}
