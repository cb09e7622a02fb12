//! The training and validation windows of a dataset: split by recording (a hash of each
//! recording's name and the seed, so a recording stays on its side as a dataset grows), the
//! split a model stored checked against the dataset it resumes or distils on, and the fixed
//! batches evaluations take.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use crate::model::network::config::Config;
use crate::model::policy::checkpoint::ModelState;
use crate::model::ModelError;
use crate::store::Dataset;
use crate::window::Windows;

/// The training and validation windows of a dataset under a config.
pub struct Split {
    pub windows: Arc<Windows>,
    /// Window indices of each side.
    pub train: Vec<usize>,
    pub validation: Vec<usize>,
    /// Recording indices of each side, and their names (what a model stores).
    pub train_set: Vec<usize>,
    pub validation_set: Vec<usize>,
    pub train_recordings: Vec<String>,
    pub validation_recordings: Vec<String>,
}

/// Open `dataset` with the windows `config` needs and split it by recording, by a hash of
/// their names (a fresh run).
pub fn split(dataset: &Path, config: &Config, seed: u64) -> Result<Split, ModelError> {
    let windows = open_windows(dataset, config)?;
    let (tr, va) = windows.split(config.train.validation, seed);
    Split::new(dataset, windows, tr, va)
}

/// The split a model was trained with, by the recording names its state stored, on
/// `dataset`. `Err` names the stored recordings the dataset lacks and the dataset's
/// recordings the model has never seen (either would move windows across the split).
pub fn stored_split(
    dataset: &Path,
    config: &Config,
    state: &ModelState,
) -> Result<Split, SplitMismatch> {
    let windows = open_windows(dataset, config).map_err(SplitMismatch::Other)?;
    let ds = windows.dataset();
    let find = |names: &[String], missing: &mut Vec<String>| -> Vec<usize> {
        names
            .iter()
            .filter_map(|n| {
                let i = ds.find(n);
                if i.is_none() {
                    missing.push(n.clone());
                }
                i
            })
            .collect()
    };
    let mut missing = Vec::new();
    let tr = find(&state.train_recordings, &mut missing);
    let va = find(&state.validation_recordings, &mut missing);
    let unseen: Vec<String> = ds
        .recordings()
        .iter()
        .map(|r| r.meta.name.clone())
        .filter(|n| !state.train_recordings.contains(n) && !state.validation_recordings.contains(n))
        .collect();
    let split = Split::new(dataset, windows, tr, va);
    if missing.is_empty() && unseen.is_empty() {
        return split.map_err(SplitMismatch::Other);
    }
    let changes = SplitChanges {
        dataset: dataset.to_path_buf(),
        missing,
        unseen,
    };
    match split {
        Ok(split) => Err(SplitMismatch::Differs {
            changes,
            split: Box::new(split),
        }),
        Err(e) => {
            tracing::warn!("{changes}");
            Err(SplitMismatch::Other(e))
        }
    }
}

/// How a dataset's recordings differ from the ones a model was trained and validated on.
#[derive(Debug, Clone)]
pub struct SplitChanges {
    pub dataset: PathBuf,
    /// The model's recordings the dataset no longer has.
    pub missing: Vec<String>,
    /// The dataset's recordings outside the model's split.
    pub unseen: Vec<String>,
}

impl std::fmt::Display for SplitChanges {
    /// "DATASET: lacks recordings ...; has recordings ...".
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let mut parts = Vec::new();
        if !self.missing.is_empty() {
            parts.push(format!(
                "lacks recordings the model was trained or validated on: {}",
                self.missing.join(", ")
            ));
        }
        if !self.unseen.is_empty() {
            parts.push(format!(
                "has recordings outside the model's split: {}",
                self.unseen.join(", ")
            ));
        }
        write!(f, "{}: {}", self.dataset.display(), parts.join("; "))
    }
}

/// Why [`stored_split`] could not reproduce a model's split.
pub enum SplitMismatch {
    /// The dataset's recordings are not the model's (`changes` names them); `split` is what
    /// is left of the stored split.
    Differs {
        changes: SplitChanges,
        split: Box<Split>,
    },
    Other(ModelError),
}

impl SplitMismatch {
    /// Go on with what is left of the stored split, warning what changed.
    pub fn keep_the_rest(self) -> Result<Split, ModelError> {
        match self {
            SplitMismatch::Differs { changes, split } => {
                tracing::warn!("{changes}; going on with the model's recordings that are left");
                Ok(*split)
            }
            SplitMismatch::Other(e) => Err(e),
        }
    }
}

impl From<SplitMismatch> for ModelError {
    fn from(m: SplitMismatch) -> ModelError {
        match m {
            SplitMismatch::Differs { changes, .. } => ModelError::SplitChanged(changes),
            SplitMismatch::Other(e) => e,
        }
    }
}

fn open_windows(dataset: &Path, config: &Config) -> Result<Arc<Windows>, ModelError> {
    let ds = Arc::new(Dataset::open(dataset)?);
    Ok(Arc::new(Windows::new(ds, config.window_spec())?))
}

impl Split {
    fn new(
        dataset: &Path,
        windows: Arc<Windows>,
        tr: Vec<usize>,
        va: Vec<usize>,
    ) -> Result<Split, ModelError> {
        let names = |r: &[usize]| -> Vec<String> {
            r.iter()
                .map(|&i| windows.dataset().recordings()[i].meta.name.clone())
                .collect()
        };
        let (train_recordings, validation_recordings) = (names(&tr), names(&va));
        let train = windows.of_recordings(&tr);
        let validation = windows.of_recordings(&va);
        let (train_set, validation_set) = (tr, va);
        if train.is_empty() {
            return Err(ModelError::NoTrainingWindows {
                dataset: dataset.to_path_buf(),
            });
        }
        Ok(Split {
            windows,
            train,
            validation,
            train_set,
            validation_set,
            train_recordings,
            validation_recordings,
        })
    }
}
