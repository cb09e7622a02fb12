//! The SoccerDiffusion policy (DESIGN §8) on burn: encoders, ResNet-18, the noise-predicting
//! decoder, DDPM training, DDIM sampling, checkpoints.

use std::path::{Path, PathBuf};

pub mod checkpoint;
pub mod config;
pub mod curve;
pub mod distill;
pub mod infer;
pub mod inputs;
pub mod layers;
pub mod modes;
pub mod net;
pub mod player;
pub mod plot;
pub mod replay;
pub mod resnet;
pub mod sample;
pub mod schedule;
pub mod synthetic;
pub mod train;

pub use checkpoint::Trained;
pub use config::{Config, ModelConfig, TrainConfig};
pub use net::SoccerDiffusion;
pub use schedule::NoiseSchedule;

use crate::store::StoreError;
use crate::window::WindowError;

/// A progress bar on stderr for `total` units (hidden when `show` is false); `label` names
/// the work and `unit` what is counted.
pub fn progress(show: bool, total: u64, label: &str, unit: &str) -> indicatif::ProgressBar {
    if !show {
        return indicatif::ProgressBar::hidden();
    }
    let bar = indicatif::ProgressBar::new(total);
    let template =
        format!("{{spinner}} {label} [{{bar:30}}] {{pos}}/{{len}} {unit} {{msg}} ({{eta}})");
    bar.set_style(
        indicatif::ProgressStyle::with_template(&template)
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    bar
}

/// The `q`-quantile of `v` (sorted in place); NaN when empty.
pub fn quantile(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    match v.len() {
        0 => f64::NAN,
        n => v[((n - 1) as f64 * q).round() as usize],
    }
}

/// The CPU device (burn's `flex` backend, multi-threaded through rayon).
pub fn cpu() -> burn::tensor::Device {
    burn::tensor::Device::flex()
}

#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("config: {0}")]
    Config(String),
    #[error("{0}")]
    Data(String),
    #[error("{path}: {message}")]
    Checkpoint { path: PathBuf, message: String },
    #[error(transparent)]
    Window(#[from] WindowError),
    #[error(transparent)]
    Store(#[from] StoreError),
    #[error("{bag}: {source}")]
    Import {
        bag: PathBuf,
        source: crate::import::ImportError,
    },
    #[error(transparent)]
    Write(#[from] crate::bag::WriteError),
}

impl ModelError {
    pub fn io(path: &Path, source: std::io::Error) -> ModelError {
        ModelError::Io {
            path: path.to_path_buf(),
            source,
        }
    }

    pub fn checkpoint(path: &Path, message: impl std::fmt::Display) -> ModelError {
        ModelError::Checkpoint {
            path: path.to_path_buf(),
            message: message.to_string(),
        }
    }
}
