//! The SoccerDiffusion policy (DESIGN §8) on burn: encoders, ResNet-18, the noise-predicting
//! decoder, DDPM training, DDIM sampling, checkpoints.

use std::path::{Path, PathBuf};

// The rooms, bottom to top; each uses only those above it in this list (docs/architecture.md,
// held by tests/architecture.rs).
mod diffusion;
mod embed;
mod engine;
mod inference;
mod kernels;
mod network;
mod policy;
mod training;

// Configure, train, distill, sample, replay.
pub use embed::{embed, EmbedReport};
pub use engine::execution::ExecutionScore;
pub use engine::replay::{replay, write_commands, ReplayOptions, ReplayReport};
pub use engine::timing::{EngineTiming, Sample};
pub use inference::frozen::FrozenBackbone;
pub use network::backbone::Backbone;
pub use network::config::{Config, ImageBackbone, ModelConfig, TrainConfig};
pub use network::weights::{load_image_weights, load_resnet18};
pub use policy::checkpoint::{LossPoint, ModelState, Trained};
pub use policy::modes::{modes, Mode, Modes};
pub use policy::sample::{mse, score, wrap_angle, SampleScore};
pub use training::distill::{distill, DistillOptions, DistillReport, DEFAULT_DISTILL_STEPS};
pub use training::split::{split, Split, SplitChanges};
pub use training::train::{train, TrainOptions, TrainReport};
// Run the policy live: the engine and the delay-compensating player.
pub use engine::frame_stage::FrameStage;
pub use engine::infer::{Engine, TickInput};
pub use engine::player::{Clock, Executed, FakeClock, Player, SystemClock, Trajectory};
// The network and the diffusion, for benchmarks and for checking against other
// implementations.
pub use diffusion::noise::gaussian;
pub use diffusion::schedule::{NoiseSchedule, Prediction, Weighting};
pub use inference::frame_encoder::FrameEncoder;
pub use inference::packed_net::{OneWindow, PackedMemory, PackedNet};
pub use kernels::host::{host, tensor3};
pub use network::inputs::{game_state_index, Normalization};
pub use network::net::{FrameInput, Inputs, Memory, SoccerDiffusion};
pub use network::resnet::ResNet18;
pub use network::synthetic::{batch as synthetic_batch, Jitter};
pub use policy::sample::{ddim_from_latents, ddim_with, one_step};
pub use training::adamw::adamw;
pub use training::gradients::gradients;
pub use training::train::{diffusion_loss, Noised};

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

/// Runs `f` on one of rayon's worker threads (inline when called on one). Called from
/// outside the pool, every parallel step would be handed to the pool and the caller put to
/// sleep until it is done, two thread wake-ups per step; from a worker the other worker
/// steals half of it instead.
pub(crate) fn on_workers<T: Send>(f: impl FnOnce() -> T + Send) -> T {
    rayon::scope(|_| f())
}

/// The CPU device (burn's `flex` backend, multi-threaded through rayon).
pub fn cpu() -> burn::tensor::Device {
    burn::tensor::Device::flex()
}

/// The CPU device for training (with autodiff). A training step allocates and frees the
/// same tensors every step; glibc hands the larger of them back to the kernel on free and
/// faults them in (zeroed) again on the next step. Its allocator is told to keep them: no
/// `mmap` (blocks of any size come from the heap), trim only above 1 GiB free. sd-default,
/// batch 16: without images 212 k -> 68 k page faults in 15 steps, the step ~10% faster;
/// with 10 frames (activations up to 500 MB each) a step 44-47 s -> 26-29 s, together
/// with huge pages for large blocks from the binary's allocator ([`crate::huge_pages`]);
/// ~1 GB more resident. Process-wide and once.
pub fn training_device() -> burn::tensor::Device {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        static KEEP: std::sync::Once = std::sync::Once::new();
        KEEP.call_once(|| {
            // SAFETY: mallopt only sets the allocator's tunables; any value is valid.
            unsafe {
                libc::mallopt(libc::M_TRIM_THRESHOLD, 1 << 30);
                libc::mallopt(libc::M_TOP_PAD, 256 << 20);
                libc::mallopt(libc::M_MMAP_MAX, 0);
            }
        });
    }
    crate::huge_pages::enable();
    cpu().autodiff()
}

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ModelError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error(
        "{given}: neither a preset (tiny, default, paper, sd-default, sd-larger) nor a config file"
    )]
    UnknownConfig { given: String },
    #[error("{path}: {reason}")]
    BadConfig { path: PathBuf, reason: String },
    #[error("{0} is already a distilled one-step model")]
    AlreadyDistilled(PathBuf),
    #[error(
        "{path}: image weights given but the config has no backbone to train (use_images false)"
    )]
    NoImageBackbone { path: PathBuf },
    #[error("{dataset}: recording {recording} holds {dims}-float frame features that soccerdata did not make (SoccerDiffusion's own?); --replace overwrites them")]
    ForeignEmbeddings {
        dataset: PathBuf,
        recording: String,
        dims: usize,
    },
    #[error("a frozen {backbone} needs its weights: --image-weights FILE, the file `soccerdata embed` was given")]
    FrozenNeedsWeights { backbone: &'static str },
    #[error("{path}: its SHA-256 is {found}, the config's frozen_weights_sha256 is {expected}")]
    FrozenWeightsDiffer {
        path: PathBuf,
        expected: String,
        found: String,
    },
    #[error("{dataset}: {recording}'s stored features were made by {made_by}, not by the model's frozen {backbone} {expected}: run `soccerdata embed --backbone {backbone} --weights` with the model's weights")]
    FeaturesFromOtherWeights {
        dataset: PathBuf,
        recording: String,
        made_by: String,
        backbone: &'static str,
        expected: String,
    },
    #[error("{dataset}: no ticks in the training recordings to fit normalisation on")]
    NoTicks { dataset: PathBuf },
    #[error("{dataset}: no training windows (recordings shorter than history + target?)")]
    NoTrainingWindows { dataset: PathBuf },
    #[error("{what} loss became {value} at step {step}")]
    Diverged {
        what: &'static str,
        value: f64,
        step: usize,
    },
    #[error("{0}: resuming would move windows across the train/validation split")]
    SplitChanged(training::split::SplitChanges),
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
