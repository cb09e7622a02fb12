//! DDPM training: AdamW, linear warm-up then cosine learning rate, per-parameter gradient
//! clipping, optional EMA with warm-up, validation loss on held-out recordings, checkpoints that
//! `--resume` continues from exactly (batch order and noise are functions of seed and step).

use std::any::Any;
use std::collections::HashMap;
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use burn::module::{Module, ModuleMapper, ModuleVisitor, Param, ParamId};
use burn::optim::{GradientsParams, ModuleOptimizer};
use burn::tensor::{Device, Tensor, TensorData};

use crate::model::network::weights::load_image_weights;

use super::adamw::adamw;
use super::curve;
use super::gradients::gradients;
use super::split::{split, stored_split, Split};
use crate::model::diffusion::noise::draw_noise;
use crate::model::diffusion::schedule::{NoiseSchedule, Prediction, Weighting};
use crate::model::inference::frozen::FrozenBackbone;
use crate::model::network::config::{Config, ModelConfig};
use crate::model::network::inputs::Normalization;
use crate::model::network::net::{Inputs, SoccerDiffusion};
use crate::model::policy::checkpoint::{LossPoint, ModelState, Trained, OPTIMIZER};
use crate::model::policy::sample::fixed_batches;
use crate::model::policy::sample::SampleScore;
use crate::model::ModelError;
use crate::rng::SplitMix;
use crate::store::write_atomic;
use crate::window::{epoch_order, Batch};

#[derive(Debug, Clone, Default)]
pub struct TrainOptions {
    /// Overrides the config's `max_steps` and `epochs`.
    pub max_steps: Option<usize>,
    pub seed: u64,
    /// Continue from the checkpoint in the output directory.
    pub resume: bool,
    /// ImageNet ResNet-18 weights (torchvision names) to start the backbone from, or a
    /// frozen backbone's weights.
    pub image_weights: Option<PathBuf>,
    pub progress: bool,
    /// Train on the first CUDA GPU instead of the CPU.
    #[cfg(feature = "cuda")]
    pub gpu: bool,
}

/// What a run did.
#[derive(Debug, Clone, serde::Serialize)]
pub struct TrainReport {
    pub steps: usize,
    pub train_windows: usize,
    pub validation_windows: usize,
    /// Validation loss (the training objective) before the first step and after the last.
    pub first_validation: Option<f64>,
    pub last_validation: Option<f64>,
    pub last_train: f64,
    pub windows_per_s: f64,
    /// Sampled trajectories (the saved model's own sampler) against the recorded futures of
    /// held-out windows, beside the zero-order hold.
    pub held_out: Option<SampleScore>,
    /// Fraction of the held-out recordings' commands that normalise beyond the sampler's
    /// clip: values the model can never produce there.
    pub held_out_beyond_clip: Option<f64>,
}

impl std::fmt::Display for TrainReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let v = |x: Option<f64>| x.map_or("-".to_string(), |x| format!("{x:.4}"));
        write!(
            f,
            "{} steps on {} windows ({} held out): validation loss {} -> {}, {:.0} windows/s",
            self.steps,
            self.train_windows,
            self.validation_windows,
            v(self.first_validation),
            v(self.last_validation),
            self.windows_per_s
        )?;
        if let Some(s) = &self.held_out {
            write!(
                f,
                "; held-out sample MSE {:.5} rad^2, zero-order hold {:.5} (ratio {:.3}) on {} windows",
                s.sample_mse,
                s.hold_mse,
                s.sample_mse / s.hold_mse.max(1e-12),
                s.windows
            )?;
            if s.sample_mse > s.hold_mse {
                write!(
                    f,
                    ". On these windows the model predicts worse than holding the last command"
                )?;
            }
        }
        if let Some(b) = self.held_out_beyond_clip {
            write!(
                f,
                "; {:.3}% of held-out commands beyond the clip",
                100.0 * b
            )?;
        }
        Ok(())
    }
}

/// An exponential moving average of the loss for display (the first value starts it).
pub fn smooth(running: f64, value: f64) -> f64 {
    if running.is_nan() {
        value
    } else {
        0.95 * running + 0.05 * value
    }
}

/// The learning rate at `step`: linear warm-up, then cosine decay to 10% at `total`.
pub fn learning_rate(base: f64, warmup: usize, total: usize, step: usize) -> f64 {
    if step < warmup {
        return base * (step + 1) as f64 / warmup as f64;
    }
    let span = total.saturating_sub(warmup).max(1) as f64;
    let p = ((step - warmup) as f64 / span).min(1.0);
    base * (0.1 + 0.9 * 0.5 * (1.0 + (std::f64::consts::PI * p).cos()))
}

/// `value`, or [`ModelError::Diverged`] when it is not finite.
pub(crate) fn finite(value: f64, what: &'static str, step: usize) -> Result<f64, ModelError> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(ModelError::Diverged { what, value, step })
    }
}

/// The denoising loss of one batch: the network's output against what it predicts (the
/// noise, or the clean trajectory), per sample weighted by the schedule's [`Weighting`].
pub fn diffusion_loss(
    net: &SoccerDiffusion,
    norm: &Normalization,
    schedule: &NoiseSchedule,
    batch: &Batch,
    images: bool,
    rng: &mut SplitMix,
    device: &Device,
) -> Tensor<1> {
    Noised::new(norm, schedule, batch, images, rng, device).loss(net, 0..batch.size)
}

/// A batch made ready for the denoising loss: its inputs, its trajectories noised at drawn
/// steps, what the network is to output, and each sample's weight.
pub struct Noised {
    pub inputs: Inputs,
    pub x_t: Tensor<3>,
    pub t: Vec<usize>,
    pub truth: Tensor<3>,
    /// Each sample's weight (the schedule's [`Weighting`]); `None` when all are 1.
    weights: Option<Vec<f32>>,
}

impl Noised {
    pub fn new(
        norm: &Normalization,
        schedule: &NoiseSchedule,
        batch: &Batch,
        images: bool,
        rng: &mut SplitMix,
        device: &Device,
    ) -> Noised {
        let inputs = norm.inputs(batch, images, device);
        let x0 = norm.target(batch, device);
        let [b, f, _] = x0.dims();
        let (t, noise) = draw_noise(rng, b, f, schedule.steps(), device);
        let x_t = schedule.add_noise(x0.clone(), noise.clone(), &t);
        let truth = match schedule.prediction {
            Prediction::Epsilon => noise,
            Prediction::Sample => x0,
        };
        let weights = (schedule.weighting != Weighting::Plain).then(|| {
            t.iter()
                .map(|&t| {
                    let snr = schedule.snr(t);
                    let w = schedule
                        .weighting
                        .weight(schedule.prediction, snr, schedule.snr_gamma);
                    w as f32
                })
                .collect()
        });
        Noised {
            inputs,
            x_t,
            t,
            truth,
            weights,
        }
    }

    /// A batch already noised (a benchmark's fixed inputs), its samples weighted alike.
    pub fn given(inputs: Inputs, x_t: Tensor<3>, t: Vec<usize>, truth: Tensor<3>) -> Noised {
        Noised {
            inputs,
            x_t,
            t,
            truth,
            weights: None,
        }
    }

    /// The batch's loss and gradients, in two halves side by side unless the frames come
    /// as pixels ([`gradients`]).
    pub fn gradients(&self, net: &SoccerDiffusion, device: &Device) -> (f64, GradientsParams) {
        let split = !self.inputs.has_pixels();
        gradients(net, self.t.len(), split, device, |net, r| self.loss(net, r))
    }

    /// The loss of the windows `range` as their share of the batch's mean: the shares of
    /// the parts of a batch sum to its loss.
    pub fn loss(&self, net: &SoccerDiffusion, range: Range<usize>) -> Tensor<1> {
        let b = self.t.len();
        let (start, len) = (range.start, range.len());
        let whole = len == b;
        let part = |x: &Tensor<3>| {
            if whole {
                x.clone()
            } else {
                x.clone().narrow(0, start, len)
            }
        };
        let inputs = if whole {
            self.inputs.clone()
        } else {
            self.inputs.narrow(range.clone())
        };
        let output = net.forward(&inputs, part(&self.x_t), &self.t[range.clone()]);
        let per_sample = (output - part(&self.truth))
            .powi_scalar(2)
            .mean_dim(2)
            .mean_dim(1)
            .reshape([len]);
        let weighted = match &self.weights {
            None => per_sample,
            Some(w) => {
                let w = TensorData::new(w[range].to_vec(), [len]);
                per_sample * Tensor::from_data(w, &self.x_t.device())
            }
        };
        weighted.sum().div_scalar(b as f32)
    }
}

/// Mean loss over fixed validation batches with fixed noise (comparable across steps).
pub fn validation_loss(
    net: &SoccerDiffusion,
    norm: &Normalization,
    schedule: &NoiseSchedule,
    batches: &[Batch],
    images: bool,
    device: &Device,
) -> Option<f64> {
    if batches.is_empty() {
        return None;
    }
    let mut rng = SplitMix(0x5EED_0F7A_11E5);
    let total: f64 = batches
        .iter()
        .map(|b| {
            let l = diffusion_loss(net, norm, schedule, b, images, &mut rng, device);
            l.into_scalar::<f32>() as f64
        })
        .sum();
    Some(total / batches.len() as f64)
}

/// Train a model on `dataset` into `out` (a model directory).
pub fn train(
    dataset: &Path,
    mut config: Config,
    out: &Path,
    opts: &TrainOptions,
) -> Result<TrainReport, ModelError> {
    if let Some(m) = opts.max_steps {
        config.train.max_steps = m;
        config.train.epochs = None;
    }
    #[cfg(feature = "cuda")]
    let device = match opts.gpu {
        true => burn::tensor::Device::cuda(0).autodiff(),
        false => crate::model::training_device(),
    };
    #[cfg(not(feature = "cuda"))]
    let device = crate::model::training_device();
    std::fs::create_dir_all(out).map_err(|e| ModelError::io(out, e))?;
    let resume = opts.resume && out.join("state.json").exists();
    let mut trained = start_or_resume(&config, out, opts, &device, resume)?;
    let config = trained.config.clone();
    let split = training_split(dataset, &config, &mut trained, resume)?;
    let mut run = Run::new(trained, &config, &split, out, device, resume)?;
    let net = run.trained.net.clone();
    let first_validation = if resume {
        run.trained.state.losses.iter().find_map(|p| p.validation)
    } else {
        run.validation(&net.valid())
    };
    let start = run.trained.state.step;
    let bar = crate::model::progress(opts.progress, run.total as u64, "train", "steps");
    bar.set_position(start as u64);
    let began = Instant::now();
    let net = run.train_to_total(net, &split, &bar, began)?;
    if run.step == start {
        // Nothing to do (already at max_steps): still leave a complete directory behind.
        run.trained.net = run.ema.clone().unwrap_or_else(|| net.valid());
        save_module(&net, &out.join(TRAIN_WEIGHTS))?;
        checkpoint(&run.trained, &run.optim, out)?;
    }
    bar.finish_and_clear();
    let (held_out, held_out_beyond_clip) = held_out_score(&run.trained, &split, &run.inner)?;
    Ok(TrainReport {
        held_out,
        held_out_beyond_clip,
        steps: run.step,
        train_windows: split.train.len(),
        validation_windows: split.validation.len(),
        first_validation,
        last_validation: run.last_validation,
        last_train: run.running,
        windows_per_s: run.seen as f64 / began.elapsed().as_secs_f64().max(1e-9),
    })
}

/// The model to train: the checkpoint in `out` (with the new step limits) when resuming,
/// else a fresh network from the backend seeded by `opts.seed`.
fn start_or_resume(
    config: &Config,
    out: &Path,
    opts: &TrainOptions,
    device: &Device,
    resume: bool,
) -> Result<Trained, ModelError> {
    if resume {
        let mut t = Trained::load(out, device)?;
        t.config.train.max_steps = config.train.max_steps;
        t.config.train.epochs = config.train.epochs;
        // The training weights with their parameter ids, which the optimizer state is
        // keyed by (safetensors keeps names, not ids).
        t.net = load_module(
            SoccerDiffusion::new(&t.config.model, device),
            &out.join(TRAIN_WEIGHTS),
        )?;
        return Ok(t);
    }
    device.seed(opts.seed);
    let mut config = config.clone();
    let mut net = SoccerDiffusion::new(&config.model, device);
    let m = &mut config.model;
    let frozen = match m.frozen() {
        true => Some(Arc::new(frozen_backbone(m, opts)?)),
        false => None,
    };
    if let (Some(w), None) = (&opts.image_weights, &frozen) {
        let n = load_image_weights(&mut net, w)?;
        tracing::info!("loaded {n} ResNet-18 tensors from {}", w.display());
    }
    Ok(Trained {
        norm: Normalization::identity(config.model.orientation.dims()),
        config,
        net,
        state: ModelState::new(opts.seed),
        frozen,
    })
}

/// A fresh run's frozen backbone, from `--image-weights`: the weights the config names,
/// if it names any, and named in it from now on.
fn frozen_backbone(m: &mut ModelConfig, opts: &TrainOptions) -> Result<FrozenBackbone, ModelError> {
    let w = opts
        .image_weights
        .as_ref()
        .ok_or(ModelError::FrozenNeedsWeights {
            backbone: m.frozen_backbone.name(),
        })?;
    let backbone = FrozenBackbone::load(m.frozen_backbone, w)?;
    let found = &backbone.info().weights_sha256;
    if let Some(expected) = m.frozen_weights_sha256.as_ref().filter(|e| *e != found) {
        return Err(ModelError::FrozenWeightsDiffer {
            path: w.clone(),
            expected: expected.clone(),
            found: found.clone(),
        });
    }
    m.frozen_weights_sha256 = Some(found.clone());
    Ok(backbone)
}

/// The recordings to train and validate on. A resumed run trains on the recordings it
/// started with, or refuses; a fresh one draws them and fits its normalisation on them.
fn training_split(
    dataset: &Path,
    config: &Config,
    trained: &mut Trained,
    resume: bool,
) -> Result<Split, ModelError> {
    let split = if resume {
        stored_split(dataset, config, &trained.state)?
    } else {
        split(dataset, config, trained.state.seed)?
    };
    check_stored_features(&split, trained)?;
    if split.validation.is_empty() {
        tracing::warn!(
            "{}: one recording only, so no validation split: validation loss is not reported",
            dataset.display()
        );
    }
    if !resume {
        trained.norm = Normalization::fit(
            split.windows.dataset(),
            &split.train_set,
            config.model.orientation.dims(),
        )?;
        trained.state.train_recordings = split.train_recordings.clone();
        trained.state.validation_recordings = split.validation_recordings.clone();
    }
    Ok(split)
}

/// With a frozen backbone: every recording trained or validated on that has frames holds
/// features made by the backbone's own weights, or training would learn from other
/// features than the engine computes live.
fn check_stored_features(split: &Split, trained: &Trained) -> Result<(), ModelError> {
    let Some(frozen) = &trained.frozen else {
        return Ok(());
    };
    let want = frozen.info();
    let ds = split.windows.dataset();
    for &r in split.train_set.iter().chain(&split.validation_set) {
        let Some(e) = split.windows.embeddings(r) else {
            continue;
        };
        if e.info.as_ref() != Some(want) {
            return Err(ModelError::FeaturesFromOtherWeights {
                dataset: ds.path().to_path_buf(),
                recording: ds.recordings()[r].meta.name.clone(),
                made_by: e.info.as_ref().map_or_else(
                    || {
                        format!(
                            "a backbone soccerdata has no record of ({} floats a frame)",
                            e.dims
                        )
                    },
                    |i| {
                        format!(
                            "{} {} ({} floats a frame)",
                            i.backbone, i.weights_sha256, i.dims
                        )
                    },
                ),
                backbone: frozen.backbone().name(),
                expected: want.weights_sha256.clone(),
            });
        }
    }
    Ok(())
}

/// The optimizer, with its state from `out` when resuming.
fn optimizer(config: &Config, out: &Path, resume: bool) -> Result<ModuleOptimizer, ModelError> {
    let tc = &config.train;
    let mut optim = adamw(tc.weight_decay, tc.grad_clip);
    if resume && out.join(OPTIMIZER).exists() {
        let path = out.join(OPTIMIZER);
        optim = optim
            .load(&path)
            .map_err(|e| ModelError::checkpoint(&path, e))?;
    }
    Ok(optim)
}

/// A training run between steps: everything but the training weights, which the optimizer
/// consumes and returns each step (they are passed along by value).
struct Run<'a> {
    config: &'a Config,
    out: &'a Path,
    trained: Trained,
    optim: ModuleOptimizer,
    ema: Option<SoccerDiffusion>,
    schedule: NoiseSchedule,
    val_batches: Vec<Batch>,
    /// The autodiff device (seeded per step for dropout) and its inner one (evaluation).
    device: Device,
    inner: Device,
    per_epoch: usize,
    total: usize,
    /// Optimizer steps taken, counting those of the run resumed from.
    step: usize,
    /// Windows trained on by this process.
    seen: usize,
    /// Smoothed training loss.
    running: f64,
    last_validation: Option<f64>,
}

impl<'a> Run<'a> {
    fn new(
        trained: Trained,
        config: &'a Config,
        split: &Split,
        out: &'a Path,
        device: Device,
        resume: bool,
    ) -> Result<Self, ModelError> {
        let tc = &config.train;
        let schedule = NoiseSchedule::for_model(&config.model);
        let optim = optimizer(config, out, resume)?;
        let val_batches = fixed_batches(
            &split.windows,
            &split.validation,
            tc.eval_batches,
            tc.batch_size,
        )?;
        let inner = crate::model::cpu();
        let ema = match tc.ema {
            Some(_) if resume && out.join(EMA_WEIGHTS).exists() => Some(
                load_module(
                    SoccerDiffusion::new(&config.model, &inner),
                    &out.join(EMA_WEIGHTS),
                )?
                .valid(),
            ),
            Some(_) => Some(trained.net.valid()),
            None => None,
        };
        let per_epoch = split.train.len().div_ceil(tc.batch_size.max(1));
        let total = tc.epochs.map_or(tc.max_steps, |e| e * per_epoch);
        Ok(Run {
            config,
            out,
            step: trained.state.step,
            last_validation: trained.state.losses.last().and_then(|p| p.validation),
            trained,
            optim,
            ema,
            schedule,
            val_batches,
            device,
            inner,
            per_epoch,
            total,
            seen: 0,
            running: f64::NAN,
        })
    }

    /// Trains from the current step to the total, epoch by epoch in each epoch's shuffled
    /// order (a resumed run skips the batches its epoch already had).
    fn train_to_total(
        &mut self,
        mut net: SoccerDiffusion,
        split: &Split,
        bar: &indicatif::ProgressBar,
        began: Instant,
    ) -> Result<SoccerDiffusion, ModelError> {
        let (seed, batch_size) = (self.trained.state.seed, self.config.train.batch_size);
        while self.step < self.total {
            let epoch = self.step / self.per_epoch;
            let mut order = epoch_order(&split.train, seed, epoch as u64);
            let skip = (self.step % self.per_epoch) * batch_size;
            let rest = order.split_off(skip.min(order.len()));
            for batch in split.windows.batches_in_order(rest, batch_size) {
                if self.step >= self.total {
                    break;
                }
                let batch = batch?;
                let lr;
                (net, lr) = self.take_step(net, &batch)?;
                let eval_now = self
                    .step
                    .is_multiple_of(self.config.train.eval_every.max(1))
                    || self.step == self.total;
                let validation = if eval_now { self.evaluate(&net) } else { None };
                if eval_now || self.step.is_multiple_of(10) {
                    self.trained.state.losses.push(LossPoint {
                        step: self.step,
                        train: self.running,
                        validation,
                        lr,
                    });
                }
                if eval_now {
                    self.save(&net)?;
                }
                let rate = self.seen as f64 / began.elapsed().as_secs_f64().max(1e-9);
                let running = self.running;
                bar.set_message(format!("loss {running:.4} lr {lr:.2e} {rate:.0} win/s"));
                bar.set_position(self.step as u64);
            }
        }
        Ok(net)
    }

    /// One optimizer step on `batch`; returns the updated weights and the learning rate.
    /// Noise and dropout are seeded by the step alone, so a resumed run draws as an
    /// uninterrupted one does.
    fn take_step(
        &mut self,
        net: SoccerDiffusion,
        batch: &Batch,
    ) -> Result<(SoccerDiffusion, f64), ModelError> {
        let (seed, step, tc) = (self.trained.state.seed, self.step, &self.config.train);
        let mut rng = SplitMix(seed ^ (step as u64 + 1).wrapping_mul(0xD1B5_4A32_D192_ED03));
        // Dropout draws from the backend's RNG: seeded per step, a resumed run draws
        // the same masks as an uninterrupted one.
        self.device
            .seed(seed ^ (step as u64 + 1).wrapping_mul(0x94D0_49BB_1331_11EB));
        let noised = Noised::new(
            &self.trained.norm,
            &self.schedule,
            batch,
            self.config.model.use_images,
            &mut rng,
            &self.device,
        );
        let (value, grads) = noised.gradients(&net, &self.device);
        let value = finite(value, "training", step)?;
        let lr = learning_rate(tc.lr, tc.warmup_steps, self.total, step);
        let net = self.optim.step(lr, net, grads);
        if let (Some(decay), Some(e)) = (tc.ema, self.ema.take()) {
            self.ema = Some(ema_update(e, &net, ema_decay(decay, step)));
        }
        self.step += 1;
        crate::faults::point("train-step");
        self.seen += batch.size;
        self.running = smooth(self.running, value);
        Ok((net, lr))
    }

    /// Validation loss of the weights that would be saved (the EMA's when kept).
    fn evaluate(&mut self, net: &SoccerDiffusion) -> Option<f64> {
        let snapshot = self.ema.clone().unwrap_or_else(|| net.valid());
        let validation = self.validation(&snapshot);
        self.last_validation = validation.or(self.last_validation);
        validation
    }

    fn validation(&self, net: &SoccerDiffusion) -> Option<f64> {
        validation_loss(
            net,
            &self.trained.norm,
            &self.schedule,
            &self.val_batches,
            self.config.model.use_images,
            &self.inner,
        )
    }

    /// Writes the checkpoint: training (and EMA) weights, model directory, optimizer state.
    fn save(&mut self, net: &SoccerDiffusion) -> Result<(), ModelError> {
        self.trained.state.step = self.step;
        self.trained.net = self.ema.clone().unwrap_or_else(|| net.valid());
        save_module(net, &self.out.join(TRAIN_WEIGHTS))?;
        if let Some(e) = &self.ema {
            save_module(e, &self.out.join(EMA_WEIGHTS))?;
        }
        checkpoint(&self.trained, &self.optim, self.out)
    }
}

/// The finished model sampled on held-out windows, and how much of the held-out commands
/// lie beyond its clip; `None` without a validation split.
fn held_out_score(
    trained: &Trained,
    split: &Split,
    inner: &Device,
) -> Result<(Option<SampleScore>, Option<f64>), ModelError> {
    if split.validation.is_empty() {
        return Ok((None, None));
    }
    let score = crate::model::policy::sample::score(
        trained,
        &split.windows,
        &split.validation,
        SCORE_WINDOWS,
        None,
        inner,
    )?;
    let beyond = trained.norm.beyond_clip(
        split.windows.dataset(),
        &split.validation_set,
        trained.config.model.clip_sample,
    );
    Ok((Some(score), beyond))
}

/// Held-out windows the finished model samples for its report.
const SCORE_WINDOWS: usize = 256;

/// The training weights in burn's own format, which keeps parameter ids.
const TRAIN_WEIGHTS: &str = "train.bpk";
/// The EMA weights, likewise (its ids are the training weights' ids).
const EMA_WEIGHTS: &str = "ema.bpk";

fn save_module(net: &SoccerDiffusion, path: &Path) -> Result<(), ModelError> {
    let bytes = net
        .clone()
        .into_record()
        .into_bytes()
        .map_err(|e| ModelError::checkpoint(path, e))?;
    write_atomic(path, &bytes).map_err(|e| ModelError::checkpoint(path, e))
}

fn load_module(net: SoccerDiffusion, path: &Path) -> Result<SoccerDiffusion, ModelError> {
    let bytes = std::fs::read(path).map_err(|e| ModelError::io(path, e))?;
    let record = burn::store::ModuleRecord::from_bytes(burn::tensor::Bytes::from_bytes_vec(bytes))
        .map_err(|e| ModelError::checkpoint(path, e))?;
    net.try_load_record(record)
        .map_err(|e| ModelError::checkpoint(path, e))
}

/// Model directory, optimizer state and loss curve, each written atomically.
fn checkpoint(trained: &Trained, optim: &ModuleOptimizer, out: &Path) -> Result<(), ModelError> {
    std::fs::create_dir_all(out).map_err(|e| ModelError::io(out, e))?;
    let path = out.join(OPTIMIZER);
    let bytes = optim
        .into_bytes()
        .map_err(|e| ModelError::checkpoint(&path, e))?;
    write_atomic(&path, &bytes).map_err(|e| ModelError::checkpoint(&path, e))?;
    let path = out.join("loss.svg");
    let svg = curve::svg(&trained.state.losses, "denoising loss")
        .map_err(|e| ModelError::checkpoint(&path, e))?;
    write_atomic(&path, svg.as_bytes()).map_err(|e| ModelError::checkpoint(&path, e))?;
    trained.save(out)
}

/// Collects each parameter's current value (detached) by id.
struct Collect(HashMap<ParamId, Box<dyn Any + Send>>);

impl ModuleVisitor for Collect {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        self.0.insert(param.id, Box::new(param.val().inner()));
    }
}

/// `ema <- decay * ema + (1 - decay) * current`, parameter by parameter.
struct Blend {
    current: HashMap<ParamId, Box<dyn Any + Send>>,
    decay: f64,
}

impl ModuleMapper for Blend {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let Some(cur) = self
            .current
            .remove(&param.id)
            .and_then(|b| b.downcast::<Tensor<D>>().ok())
        else {
            return param;
        };
        let decay = self.decay;
        param.map(|old| old.mul_scalar(decay) + cur.mul_scalar(1.0 - decay))
    }
}

/// The EMA decay for optimizer step `step` (0-based): diffusers' warm-up
/// `min(decay, (1 + step) / (10 + step))`, and 0 at the first step, so the average starts at
/// the first trained weights instead of carrying the random initialisation for thousands of
/// steps.
pub fn ema_decay(decay: f64, step: usize) -> f64 {
    if step == 0 {
        return 0.0;
    }
    let s = step as f64;
    decay.min((1.0 + s) / (10.0 + s))
}

/// One EMA update of `ema` towards `net`.
pub fn ema_update(ema: SoccerDiffusion, net: &SoccerDiffusion, decay: f64) -> SoccerDiffusion {
    let mut collect = Collect(HashMap::new());
    net.visit(&mut collect);
    ema.map(&mut Blend {
        current: collect.0,
        decay,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::Config;
    use burn::module::Module;

    /// The report says in words when the held-out samples lose to the hold, and only then.
    #[test]
    fn the_report_says_when_the_model_loses_to_the_hold() {
        let report = |sample_mse| TrainReport {
            steps: 10,
            train_windows: 100,
            validation_windows: 20,
            first_validation: Some(1.0),
            last_validation: Some(0.5),
            last_train: 0.5,
            windows_per_s: 100.0,
            held_out: Some(SampleScore {
                windows: 20,
                sample_mse,
                hold_mse: 0.01,
            }),
            held_out_beyond_clip: None,
        };
        let words = "worse than holding the last command";
        assert!(report(0.04).to_string().contains(words));
        assert!(!report(0.005).to_string().contains(words));
    }

    #[test]
    fn ema_moves_each_weight_towards_the_model() {
        let d = crate::model::cpu();
        let cfg = Config::tiny().model;
        let net = SoccerDiffusion::new(&cfg, &d);
        let ema = net.valid();
        let moved = net.clone().map(&mut Shift(1.0));
        let blended = ema_update(ema, &moved, 0.75);
        let w = |m: &SoccerDiffusion| -> Vec<f32> {
            m.traj_out.weight.val().into_data().try_to_vec().unwrap()
        };
        for (b, o) in w(&blended).iter().zip(w(&net)) {
            assert!((b - (o + 0.25)).abs() < 1e-6, "{b} vs {o} + 0.25");
        }
    }

    #[test]
    fn ema_warms_up_as_diffusers_does() {
        assert_eq!(ema_decay(0.999, 0), 0.0);
        assert!((ema_decay(0.999, 1) - 2.0 / 11.0).abs() < 1e-12);
        assert!((ema_decay(0.999, 90) - 91.0 / 100.0).abs() < 1e-12);
        assert_eq!(ema_decay(0.999, 1_000_000), 0.999);
        // The first step's weights keep the product of the later decays: ~3.5e-21 after
        // 1000 steps with the warm-up, where a flat 0.999 would leave 37% (of the random
        // initialisation, without the zero first decay).
        let first_share: f64 = (1..1000).map(|s| ema_decay(0.999, s)).product();
        assert!(first_share < 1e-20, "{first_share}");
    }

    #[test]
    fn learning_rate_warms_up_then_decays_to_a_tenth() {
        assert!((learning_rate(1.0, 10, 100, 0) - 0.1).abs() < 1e-12);
        assert!((learning_rate(1.0, 10, 100, 9) - 1.0).abs() < 1e-12);
        assert!((learning_rate(1.0, 10, 100, 100) - 0.1).abs() < 1e-12);
        assert!(learning_rate(1.0, 10, 100, 50) < 1.0);
    }

    /// Adds a constant to every float parameter.
    struct Shift(f64);

    impl ModuleMapper for Shift {
        fn map_float<const D: usize>(&mut self, p: Param<Tensor<D>>) -> Param<Tensor<D>> {
            let c = self.0;
            p.map(|t| t.add_scalar(c))
        }
    }
}
