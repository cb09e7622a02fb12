//! `Model`: a trained (or distilled) model directory, loaded once, sampling futures for
//! windows handed in as dicts of arrays (`Windows[k]`, `Windows.batch`, or built live).

use std::path::PathBuf;
use std::sync::Mutex;

use numpy::PyArrayMethods;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use soccerdata::joints::JOINT_COUNT;
use soccerdata::model::{cpu, Trained};
use soccerdata::window::Batch;

use crate::arrays::{dict_windows, Expected};
use crate::dataset::Dataset;
use crate::windows::Windows;
use crate::{error, to_python};

/// A model directory written by `soccerdata train` or `soccerdata distill`.
#[pyclass(frozen, module = "soccerdata._soccerdata")]
pub struct Model {
    trained: Mutex<Trained>,
    path: PathBuf,
}

#[pymethods]
impl Model {
    #[new]
    fn new(py: Python<'_>, path: PathBuf) -> PyResult<Self> {
        let trained = py.detach(|| Trained::load(&path, &cpu())).map_err(error)?;
        Ok(Model {
            trained: Mutex::new(trained),
            path,
        })
    }

    #[getter]
    fn path(&self) -> PathBuf {
        self.path.clone()
    }

    /// Whether this is a distilled one-step student.
    #[getter]
    fn distilled(&self) -> PyResult<bool> {
        Ok(self.lock()?.state.distilled)
    }

    /// The resolved `config.json` of the model directory (model, train and distill).
    #[getter]
    fn config<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        to_python(py, &self.lock()?.config)
    }

    /// The windows of `dataset` as this model takes them (its history, target, frames and
    /// rotation), every tick (stride 1, still windows kept, as `soccerdata sample`).
    #[pyo3(signature = (dataset, *, threads=0))]
    fn windows(&self, py: Python<'_>, dataset: &Dataset, threads: usize) -> PyResult<Windows> {
        let mut spec = self.lock()?.config.window_spec();
        spec.stride = 1;
        spec.skip_still = false;
        Windows::serve(py, dataset, spec, threads)
    }

    /// Sampled futures in radians for one window (`[target, 20]`; with `samples=n`,
    /// `[n, target, 20]`, each from its own noise) or for a batch (`[batch, target, 20]`).
    #[pyo3(signature = (window, *, samples=None, steps=None, seed=0))]
    fn _sample<'py>(
        &self,
        py: Python<'py>,
        window: &Bound<'py, PyDict>,
        samples: Option<usize>,
        steps: Option<usize>,
        seed: u64,
    ) -> PyResult<Bound<'py, PyAny>> {
        let trained = self.lock()?;
        let spec = trained.config.window_spec();
        let feature_dims = trained
            .frozen
            .as_ref()
            .map(|f| f.backbone().dims())
            .unwrap_or(0);
        let want = Expected {
            spec: &spec,
            feature_dims,
        };
        let (windows, single) = dict_windows(window, &want)?;
        let device = cpu();
        let (out, size) = match samples {
            Some(n) if single && n > 0 => (
                py.detach(|| trained.samples_of(&windows[0], n, steps, seed, &device)),
                n,
            ),
            Some(_) => {
                return Err(pyo3::exceptions::PyValueError::new_err(
                    "samples=n takes one window and n >= 1",
                ))
            }
            None => {
                let batch = Batch::stack(&windows);
                (
                    py.detach(|| trained.sample_batch(&batch, steps, seed, &device)),
                    batch.size,
                )
            }
        };
        let f = trained.config.model.target;
        let shape: Vec<usize> = match (single, samples) {
            (true, None) => vec![f, JOINT_COUNT],
            _ => vec![size, f, JOINT_COUNT],
        };
        numpy::PyArray1::from_vec(py, out)
            .reshape(shape)
            .map(|a| a.into_any())
    }
}

impl Model {
    fn lock(&self) -> PyResult<std::sync::MutexGuard<'_, Trained>> {
        self.trained.lock().map_err(|_| {
            pyo3::exceptions::PyRuntimeError::new_err("the model was poisoned by a panic")
        })
    }
}
