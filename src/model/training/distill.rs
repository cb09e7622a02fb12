//! Distillation of a teacher's deterministic DDIM into a one-step student (DESIGN §8).
//!
//! The student is the teacher's architecture, initialised from its weights. Per batch the
//! teacher's encoders compute the latents once; the teacher runs its DDIM from noise on
//! them, and the student maps the same noise, at the last diffusion step, straight to that
//! result in one decoder pass. The loss is the MSE between the two; the encoders are
//! frozen and shared, so only the decoder (step token, trajectory in/out, decoder) trains.
//!
//! The teacher's 30 decoder passes cost ten times the student's step, so its results are
//! computed for a pool of batches at a time and each is trained on `reuse` times, in a
//! fresh order each round (the precomputed pairs of Luhman & Luhman, 2021, bounded in memory).

use std::path::Path;
use std::time::Instant;

use burn::module::Module;
use burn::tensor::Tensor;

use super::adamw::adamw;
use super::curve;
use super::gradients::gradients;
use super::split::stored_split;
use super::train::{finite, learning_rate, smooth};
use crate::joints::JOINT_COUNT;
use crate::model::diffusion::noise::gaussian;
use crate::model::diffusion::schedule::NoiseSchedule;
use crate::model::network::config::Config;
use crate::model::policy::checkpoint::{LossPoint, Trained};
use crate::model::policy::sample::fixed_batches;
use crate::model::policy::sample::{ddim_from_latents, mse, one_step};
use crate::model::ModelError;
use crate::rng::SplitMix;
use crate::window::{shuffle, Batch};

/// Distillation steps when none are asked for: what a student needs to keep its teacher's
/// sharp boundary between two futures (`tests/modes.rs`; at 1000 a fifth of its samples
/// fell between them). With each teacher result used eight times they take about as long
/// as 2500 steps with a fresh teacher result each.
pub const DEFAULT_DISTILL_STEPS: usize = 10_000;

#[derive(Debug, Clone)]
pub struct DistillOptions {
    /// Default [`DEFAULT_DISTILL_STEPS`].
    pub max_steps: Option<usize>,
    /// DDIM steps of the teacher's target (default: its config's, 30).
    pub teacher_steps: Option<usize>,
    /// How many times each teacher result is trained on (1: a fresh noise draw every step).
    pub reuse: usize,
    /// Batches of teacher results held at a time.
    pub pool: usize,
    /// Peak learning rate (default: the teacher's).
    pub lr: Option<f64>,
    pub seed: u64,
    pub progress: bool,
}

impl Default for DistillOptions {
    fn default() -> Self {
        DistillOptions {
            max_steps: None,
            teacher_steps: None,
            reuse: 8,
            pool: 64,
            lr: None,
            seed: 0,
            progress: false,
        }
    }
}

/// Held-out comparison of student, teacher and the recorded future (MSE, rad²).
#[derive(Debug, Clone, serde::Serialize)]
pub struct DistillReport {
    pub steps: usize,
    pub teacher_steps: usize,
    /// Times each teacher result was trained on.
    pub reuse: usize,
    pub windows: usize,
    pub student_vs_teacher: f64,
    pub student_vs_recorded: f64,
    pub teacher_vs_recorded: f64,
    /// `student_vs_teacher / teacher_vs_recorded`: how far the student strays from its
    /// teacher, relative to the teacher's own error.
    pub ratio: f64,
    pub windows_per_s: f64,
}

impl std::fmt::Display for DistillReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} steps (each teacher result {}x); on {} held-out windows (MSE, rad^2): student vs teacher DDIM-{} {:.5}, student vs recorded {:.5}, teacher vs recorded {:.5} (ratio {:.3})",
            self.steps,
            self.reuse,
            self.windows,
            self.teacher_steps,
            self.student_vs_teacher,
            self.student_vs_recorded,
            self.teacher_vs_recorded,
            self.ratio
        )
    }
}

/// Distill the model in `teacher_dir` on `dataset` into `out`.
pub fn distill(
    teacher_dir: &Path,
    dataset: &Path,
    out: &Path,
    opts: &DistillOptions,
) -> Result<DistillReport, ModelError> {
    let inner = crate::model::cpu();
    let device = crate::model::training_device();
    let teacher = Trained::load(teacher_dir, &inner)?;
    if teacher.state.distilled {
        return Err(ModelError::AlreadyDistilled(teacher_dir.to_path_buf()));
    }
    let config = teacher.config.clone();
    let tc = &config.train;
    let total = opts.max_steps.unwrap_or(DEFAULT_DISTILL_STEPS);
    let teacher_steps = opts
        .teacher_steps
        .unwrap_or(config.model.sample_steps)
        .max(1);
    let schedule = NoiseSchedule::for_model(&config.model);
    // The teacher's own split, so its held-out recordings stay held out.
    let data = stored_split(dataset, &config, &teacher.state).or_else(|m| m.keep_the_rest())?;
    let held_out = if data.validation.is_empty() {
        tracing::warn!("one recording only: the held-out comparison uses training windows");
        &data.train
    } else {
        &data.validation
    };

    // The student: the teacher's weights, on the autodiff device, encoders frozen.
    let mut student = Trained::load(teacher_dir, &device)?.net.train();
    student.joints = student.joints.map(|e| e.freeze());
    student.commands = student.commands.map(|e| e.freeze());
    student.rotation = student.rotation.map(|e| e.freeze());
    student.images = student.images.map(|e| e.freeze());
    student.game_state = student.game_state.map(|e| e.freeze());
    let mut optim = adamw(tc.weight_decay, 0.0);
    let bar = crate::model::progress(opts.progress, total as u64, "distill", "steps");
    let mut state = teacher.state.clone();
    state.distilled = true;
    state.step = 0;
    state.losses.clear();
    let began = Instant::now();
    let (mut step, mut seen, mut running) = (0usize, 0usize, f64::NAN);
    let mut stream = Epochs::new(&data.train, tc.batch_size, opts.seed);
    let reuse = opts.reuse.max(1);
    let peak_lr = opts.lr.unwrap_or(tc.lr);
    while step < total {
        // The teacher's results for the next pool of batches, once each.
        let wanted = (total - step).div_ceil(reuse).min(opts.pool.max(1));
        let mut pool = Vec::with_capacity(wanted);
        for k in 0..wanted {
            let windows = stream.next_batch();
            let batch = data.windows.batch(&windows)?;
            let seed = opts.seed ^ ((step + k) as u64 + 1).wrapping_mul(0xA24B_AED4_963E_E407);
            let (_, _, target) = teacher_target(&teacher, &schedule, &batch, seed, teacher_steps);
            pool.push(Pair {
                windows,
                seed,
                target,
            });
        }
        for round in 0..reuse {
            let mut order: Vec<usize> = (0..pool.len()).collect();
            shuffle(&mut order, opts.seed ^ (step + round) as u64);
            for pair in order.iter().map(|&i| &pool[i]) {
                if step >= total {
                    break;
                }
                let batch = data.windows.batch(&pair.windows)?;
                let latents = teacher_latents(&teacher, &batch).map(|l| l.autodiff());
                let noise = seeded_noise(pair.seed, &batch, &config).autodiff();
                let target = pair.target.clone().autodiff();
                let [b, f, c] = noise.dims();
                // The batch in halves side by side, as in training (`model::gradients`).
                let (value, grads) = gradients(&student, b, true, &device, |net, r| {
                    let part = |x: &Tensor<3>| x.clone().narrow(0, r.start, r.len());
                    let pred = one_step(
                        net,
                        &schedule,
                        latents.as_ref().map(part).as_ref(),
                        part(&noise),
                    );
                    (pred - part(&target))
                        .powi_scalar(2)
                        .sum()
                        .div_scalar((b * f * c) as f32)
                });
                let value = finite(value, "distillation", step)?;
                let lr = learning_rate(peak_lr, tc.warmup_steps.min(total / 10), total, step);
                student = optim.step(lr, student, grads);
                step += 1;
                seen += batch.size;
                running = smooth(running, value);
                if step % 10 == 0 || step == total {
                    state.losses.push(LossPoint {
                        step,
                        train: running,
                        validation: None,
                        lr,
                    });
                }
                bar.set_message(format!("loss {running:.5} lr {lr:.2e}"));
                bar.set_position(step as u64);
            }
        }
    }
    bar.finish_and_clear();
    state.step = step;
    let windows_per_s = seen as f64 / began.elapsed().as_secs_f64().max(1e-9);
    let student = Trained {
        config: config.clone(),
        norm: teacher.norm.clone(),
        net: student.valid(),
        state,
        frozen: teacher.frozen.clone(),
    };
    let batches = fixed_batches(&data.windows, held_out, tc.eval_batches, tc.batch_size)?;
    let held = compare(&teacher, &student, &schedule, &batches, teacher_steps);
    let report = DistillReport {
        steps: step,
        teacher_steps,
        reuse,
        windows: held.windows,
        student_vs_teacher: held.student_vs_teacher,
        student_vs_recorded: held.student_vs_recorded,
        teacher_vs_recorded: held.teacher_vs_recorded,
        ratio: held.student_vs_teacher / held.teacher_vs_recorded.max(1e-12),
        windows_per_s,
    };
    student.save(out)?;
    let path = out.join("loss.svg");
    let svg = curve::svg(
        &student.state.losses,
        "distillation MSE (student vs. teacher DDIM)",
    )
    .map_err(|e| ModelError::checkpoint(&path, e))?;
    crate::store::write_atomic(&path, svg.as_bytes())
        .map_err(|e| ModelError::checkpoint(&path, e))?;
    Ok(report)
}

/// One batch of the teacher's results: which windows, the seed of their noise, the result.
struct Pair {
    windows: Vec<usize>,
    seed: u64,
    target: Tensor<3>,
}

/// The training windows in a fresh order each epoch, a batch at a time, without end.
struct Epochs<'a> {
    train: &'a [usize],
    order: Vec<usize>,
    at: usize,
    epoch: u64,
    seed: u64,
    size: usize,
}

impl<'a> Epochs<'a> {
    fn new(train: &'a [usize], size: usize, seed: u64) -> Self {
        Epochs {
            train,
            order: Vec::new(),
            at: 0,
            epoch: 0,
            seed,
            size: size.max(1),
        }
    }

    /// The next batch's window indices (the last of an epoch may be short).
    fn next_batch(&mut self) -> Vec<usize> {
        if self.at >= self.order.len() {
            self.order = self.train.to_vec();
            shuffle(&mut self.order, self.seed ^ self.epoch);
            self.epoch += 1;
            self.at = 0;
        }
        let end = (self.at + self.size).min(self.order.len());
        let batch = self.order[self.at..end].to_vec();
        self.at = end;
        batch
    }
}

/// The teacher's (frozen, shared) encoders' memory for a batch.
fn teacher_latents(teacher: &Trained, batch: &Batch) -> Option<Tensor<3>> {
    let images = teacher.config.model.use_images;
    teacher
        .net
        .encode(&teacher.norm.inputs(batch, images, &crate::model::cpu()))
}

/// The teacher's latents, the noise drawn from `seed` and its DDIM result from that noise.
fn teacher_target(
    teacher: &Trained,
    schedule: &NoiseSchedule,
    batch: &Batch,
    seed: u64,
    steps: usize,
) -> (Option<Tensor<3>>, Tensor<3>, Tensor<3>) {
    let latents = teacher_latents(teacher, batch);
    let noise = seeded_noise(seed, batch, &teacher.config);
    let target = ddim_from_latents(
        &teacher.net,
        schedule,
        latents.as_ref(),
        noise.clone(),
        steps,
    );
    (latents, noise, target)
}

/// The input noise of a batch, from its seed.
fn seeded_noise(seed: u64, batch: &Batch, config: &Config) -> Tensor<3> {
    let shape = [batch.size, config.model.target, JOINT_COUNT];
    gaussian(&mut SplitMix(seed), shape, &crate::model::cpu())
}

/// Held-out MSEs (rad²) on the same noise, averaged over windows.
struct HeldOut {
    windows: usize,
    student_vs_teacher: f64,
    student_vs_recorded: f64,
    teacher_vs_recorded: f64,
}

/// Student vs. teacher vs. recorded, in radians, on the same noise.
fn compare(
    teacher: &Trained,
    student: &Trained,
    schedule: &NoiseSchedule,
    batches: &[Batch],
    teacher_steps: usize,
) -> HeldOut {
    let (mut st, mut sr, mut tr, mut n) = (0.0, 0.0, 0.0, 0usize);
    for (i, b) in batches.iter().enumerate() {
        let (latents, noise, target) =
            teacher_target(teacher, schedule, b, 0xD157_1770 + i as u64, teacher_steps);
        let s = student.radians(one_step(&student.net, schedule, latents.as_ref(), noise));
        let t = teacher.radians(target);
        let w = b.size as f64;
        st += mse(&s, &t) * w;
        sr += mse(&s, &b.target) * w;
        tr += mse(&t, &b.target) * w;
        n += b.size;
    }
    let c = n.max(1) as f64;
    HeldOut {
        windows: n,
        student_vs_teacher: st / c,
        student_vs_recorded: sr / c,
        teacher_vs_recorded: tr / c,
    }
}

#[cfg(test)]
mod tests {
    use super::Epochs;

    #[test]
    fn every_training_window_comes_once_an_epoch_in_a_new_order() {
        let train: Vec<usize> = (100..170).collect();
        let mut epochs = Epochs::new(&train, 16, 9);
        let epoch = |e: &mut Epochs| {
            let batches: Vec<Vec<usize>> = (0..5).map(|_| e.next_batch()).collect();
            assert_eq!(
                batches.iter().map(Vec::len).collect::<Vec<_>>(),
                [16, 16, 16, 16, 6]
            );
            batches.concat()
        };
        let (first, second) = (epoch(&mut epochs), epoch(&mut epochs));
        for order in [&first, &second] {
            let mut sorted = order.clone();
            sorted.sort_unstable();
            assert_eq!(sorted, train);
        }
        assert_ne!(first, second);
    }
}
