//! `Windows`: the training windows of a dataset under one spec, as `soccerdata window
//! --json` computes them, handed out as dicts of NumPy arrays.

use std::sync::Arc;

use pyo3::exceptions::{PyIndexError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use soccerdata::window::{self, Batch, OrientationRep, Padding, WindowSpec};

use crate::arrays::batch_dict;
use crate::dataset::Dataset;
use crate::{error, same_process, unknown};

/// `images=`: frames as pixels (`True`), none (`False`), or each frame's stored feature
/// vector (`"features"`, from `soccerdata embed`).
#[derive(FromPyObject)]
pub enum Images {
    Flag(bool),
    Kind(String),
}

/// The windows of a dataset: `len()`, `w[k]` (one window) and `w.batch(indices)`.
#[pyclass(frozen, module = "soccerdata._soccerdata")]
pub struct Windows {
    pub(crate) inner: Arc<window::Windows>,
    /// Batches are built on this process's own pool (a pool made before a `fork` has no
    /// threads in the child).
    pool: rayon::ThreadPool,
    pid: u32,
}

impl Windows {
    pub(crate) fn serve(
        py: Python<'_>,
        dataset: &Dataset,
        spec: WindowSpec,
        threads: usize,
    ) -> PyResult<Self> {
        same_process(dataset.pid, "Dataset")?;
        let ds = dataset.inner.clone();
        let inner = py
            .detach(|| window::Windows::new(ds, spec))
            .map_err(error)?;
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .map_err(error)?;
        Ok(Windows {
            inner: Arc::new(inner),
            pool,
            pid: std::process::id(),
        })
    }

    fn batch_of(&self, py: Python<'_>, ks: Vec<usize>) -> PyResult<Batch> {
        same_process(self.pid, "Windows")?;
        let count = self.inner.len();
        if let Some(&bad) = ks.iter().find(|&&k| k >= count) {
            return Err(PyIndexError::new_err(format!(
                "no window {bad} (of {count})"
            )));
        }
        let inner = self.inner.clone();
        py.detach(|| self.pool.install(|| inner.batch(&ks)))
            .map_err(error)
    }
}

#[pymethods]
impl Windows {
    #[new]
    #[pyo3(signature = (dataset, *, history=100, target=10, stride=1, images=Images::Flag(true),
        image_history=10, image_size=224, padding="zeros", orientation="quaternion",
        skip_still=false, threads=0))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        dataset: &Dataset,
        history: usize,
        target: usize,
        stride: usize,
        images: Images,
        image_history: usize,
        image_size: u32,
        padding: &str,
        orientation: &str,
        skip_still: bool,
        threads: usize,
    ) -> PyResult<Self> {
        let (images, features) = match images {
            Images::Flag(on) => (on, false),
            Images::Kind(k) if k == "features" => (false, true),
            Images::Kind(k) => {
                return Err(PyValueError::new_err(format!(
                    "images={k:?}: take True, False or \"features\""
                )))
            }
        };
        let spec = WindowSpec {
            history,
            target,
            image_history,
            stride,
            padding: padding.parse::<Padding>().map_err(unknown)?,
            image_size,
            images,
            features,
            orientation: orientation.parse::<OrientationRep>().map_err(unknown)?,
            skip_still,
        };
        Windows::serve(py, dataset, spec, threads)
    }

    fn __len__(&self) -> usize {
        self.inner.len()
    }

    fn __repr__(&self) -> String {
        let s = self.inner.spec();
        format!(
            "soccerdata.Windows({} windows: history {}, target {}, stride {}, {})",
            self.inner.len(),
            s.history,
            s.target,
            s.stride,
            match (s.images, s.features) {
                (true, _) => format!("{} frames of {} px", s.image_history, s.image_size),
                (_, true) => format!("{} frames' features", s.image_history),
                _ => "no frames".to_string(),
            }
        )
    }

    /// Window `k` (negative counts from the end) as a dict of arrays.
    fn __getitem__<'py>(&self, py: Python<'py>, k: isize) -> PyResult<Bound<'py, PyDict>> {
        let n = self.inner.len() as isize;
        let i = if k < 0 { k + n } else { k };
        if i < 0 || i >= n {
            return Err(PyIndexError::new_err(format!("no window {k} (of {n})")));
        }
        let b = self.batch_of(py, vec![i as usize])?;
        batch_dict(py, b, self.inner.spec(), self.inner.feature_dims(), true)
    }

    /// Windows `indices` stacked along a leading axis, built in parallel.
    fn batch<'py>(&self, py: Python<'py>, indices: Vec<usize>) -> PyResult<Bound<'py, PyDict>> {
        let b = self.batch_of(py, indices)?;
        batch_dict(py, b, self.inner.spec(), self.inner.feature_dims(), false)
    }

    /// (recording, tick) of window `k`.
    fn position(&self, k: usize) -> PyResult<(usize, usize)> {
        self.inner.position(k).ok_or_else(|| {
            PyIndexError::new_err(format!("no window {k} (of {})", self.inner.len()))
        })
    }

    /// The windows of a deterministic split by recording (as `soccerdata train` makes it):
    /// `(train, validation)` window indices, about `validation` of the recordings held out.
    #[pyo3(signature = (validation=0.1, seed=0))]
    fn split(&self, validation: f64, seed: u64) -> (Vec<usize>, Vec<usize>) {
        let (train, val) = self.inner.split(validation, seed);
        (
            self.inner.of_recordings(&train),
            self.inner.of_recordings(&val),
        )
    }

    /// `indices` in the order epoch `epoch` of a run seeded `seed` takes them, the order
    /// `soccerdata train` walks its training windows in.
    #[staticmethod]
    #[pyo3(signature = (indices, *, seed=0, epoch=0))]
    fn epoch_order(indices: Vec<usize>, seed: u64, epoch: u64) -> Vec<usize> {
        window::epoch_order(&indices, seed, epoch)
    }

    /// Floats per frame of the features handed out (0 without `images="features"`).
    #[getter]
    fn feature_dims(&self) -> usize {
        self.inner.feature_dims()
    }
}
