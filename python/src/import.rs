//! `import_bags`: bags into a dataset, as `soccerdata import` does (a progress bar on
//! stderr, the outcome of each bag back).

use std::path::PathBuf;

use pyo3::prelude::*;
use soccerdata::import::{self, ImportOptions, ImportProfile, ImportStatus};
use soccerdata::store::{self, Format};

use crate::{error, to_python, unknown, SoccerdataError};

/// Imports `bags` into the dataset `out` with `profile` (a shipped name or a `.toml`);
/// returns each bag's outcome. With `strict`, a failed bag raises after the others
/// imported.
#[pyfunction]
#[pyo3(signature = (bags, *, profile, out, format="parquet", images=true, force=false,
    jpeg_quality=90, location=None, strict=true))]
#[allow(clippy::too_many_arguments)]
pub fn import_bags<'py>(
    py: Python<'py>,
    bags: Vec<PathBuf>,
    profile: &str,
    out: PathBuf,
    format: &str,
    images: bool,
    force: bool,
    jpeg_quality: u8,
    location: Option<String>,
    strict: bool,
) -> PyResult<Bound<'py, PyAny>> {
    let format: Format = format.parse().map_err(unknown)?;
    let profile = ImportProfile::load(profile).map_err(error)?;
    let options = ImportOptions {
        images,
        jpeg_quality,
        location,
        ..Default::default()
    };
    let outcomes = py.detach(|| -> Result<_, store::StoreError> {
        let dataset = store::create(&out, format, jpeg_quality)?;
        let progress = indicatif::MultiProgress::new();
        Ok(import::import_all(
            &bags,
            &profile,
            &options,
            dataset.as_ref(),
            force,
            &progress,
        ))
    });
    let outcomes = outcomes.map_err(error)?;
    let failed: Vec<String> = outcomes
        .iter()
        .filter(|o| o.status == ImportStatus::Failed)
        .map(|o| {
            format!(
                "{}: {}",
                o.bag.display(),
                o.reason.as_deref().unwrap_or("failed")
            )
        })
        .collect();
    if strict && !failed.is_empty() {
        return Err(SoccerdataError::new_err(format!(
            "{} of {} bags failed to import (the others were imported): {}",
            failed.len(),
            outcomes.len(),
            failed.join("; ")
        )));
    }
    to_python(py, &outcomes)
}
