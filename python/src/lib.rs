//! `soccerdata._soccerdata`: the Rust library as a Python extension module. Datasets,
//! windows and batches as NumPy arrays that own the vectors Rust built (no copy), import
//! and sampling as thin calls. The Python package around it (`python/soccerdata/`) adds
//! the PyTorch adapter; every computation stays in the Rust library.

mod arrays;
mod dataset;
mod import;
mod model;
mod windows;

use pyo3::create_exception;
use pyo3::exceptions::PyException;
use pyo3::prelude::*;

/// Large blocks (a batch with frames is about 100 MB) on transparent huge pages: faulted in
/// 2 MiB at a time instead of 4 KiB, as training does (`soccerdata::huge_pages`).
#[global_allocator]
static ALLOCATOR: soccerdata::huge_pages::HugePages = soccerdata::huge_pages::HugePages;

create_exception!(
    _soccerdata,
    SoccerdataError,
    PyException,
    "An error of the soccerdata library: its message names the file and what is wrong."
);

/// A library error as a Python exception: the message with its causes, as the CLI prints it.
fn error(e: impl std::error::Error) -> PyErr {
    let mut text = e.to_string();
    let mut source = e.source();
    while let Some(s) = source {
        let cause = s.to_string();
        if !text.contains(&cause) {
            text = format!("{text}: {cause}");
        }
        source = s.source();
    }
    SoccerdataError::new_err(text)
}

/// An unknown name among an argument's choices (a format, padding, orientation) as the
/// `ValueError` that lists them.
fn unknown(e: soccerdata::names::UnknownName) -> PyErr {
    pyo3::exceptions::PyValueError::new_err(e.to_string())
}

/// A handle made in a parent process is not used in a forked child: SQLite connections and
/// thread pools do not survive `fork`, so each process (each `DataLoader` worker) opens its
/// own.
fn same_process(made_in: u32, what: &str) -> PyResult<()> {
    if std::process::id() == made_in {
        return Ok(());
    }
    Err(pyo3::exceptions::PyRuntimeError::new_err(format!(
        "this {what} was opened in process {made_in}, not this one ({}): open one in each \
         process (soccerdata.torch.WindowDataset does so in each DataLoader worker)",
        std::process::id()
    )))
}

/// `value` as Python objects (dicts, lists, numbers, strings), through the `json` module.
fn to_python<'py>(py: Python<'py>, value: &impl serde::Serialize) -> PyResult<Bound<'py, PyAny>> {
    let text = serde_json::to_string(value).map_err(error)?;
    py.import("json")?.call_method1("loads", (text,))
}

#[pymodule]
fn _soccerdata(m: &Bound<'_, PyModule>) -> PyResult<()> {
    soccerdata::huge_pages::enable();
    m.add("SoccerdataError", m.py().get_type::<SoccerdataError>())?;
    m.add("GAME_STATES", arrays::game_state_names())?;
    m.add("JOINT_NAMES", soccerdata::joints::CANONICAL_JOINTS.to_vec())?;
    m.add_class::<dataset::Dataset>()?;
    m.add_class::<windows::Windows>()?;
    m.add_class::<model::Model>()?;
    m.add_function(wrap_pyfunction!(import::import_bags, m)?)?;
    Ok(())
}
