//! Distillation of a teacher's deterministic DDIM into a one-step student (DESIGN §8).
//!
//! The student is the teacher's architecture, initialised from its weights. Per batch the
//! teacher's encoders compute the latents once; the teacher runs its DDIM from noise on
//! them, and the student maps the same noise, at the last diffusion step, straight to that
//! result in one decoder pass. The loss is the MSE between the two; the encoders are
//! frozen and shared, so only the decoder (step token, trajectory in/out, decoder) trains.

use std::path::Path;
use std::time::Instant;

use burn::module::Module;
use burn::optim::{AdamWConfig, GradientsParams};
use burn::tensor::Tensor;

use super::checkpoint::{LossPoint, Trained};
use super::sample::{ddim_from_latents, mse, one_step};
use super::schedule::NoiseSchedule;
use super::train::{finite, fixed_batches, gaussian, learning_rate, smooth, stored_split};
use super::{curve, ModelError};
use crate::joints::JOINT_COUNT;
use crate::rng::SplitMix;
use crate::window::{shuffle, Batch};

#[derive(Debug, Clone, Default)]
pub struct DistillOptions {
    pub max_steps: Option<usize>,
    /// DDIM steps of the teacher's target (default: its config's, 30).
    pub teacher_steps: Option<usize>,
    pub seed: u64,
    pub progress: bool,
}

/// Held-out comparison of student, teacher and the recorded future (MSE, rad²).
#[derive(Debug, Clone, serde::Serialize)]
pub struct DistillReport {
    pub steps: usize,
    pub teacher_steps: usize,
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
            "{} steps; on {} held-out windows (MSE, rad^2): student vs teacher DDIM-{} {:.5}, student vs recorded {:.5}, teacher vs recorded {:.5} (ratio {:.3})",
            self.steps,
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
    let inner = super::cpu();
    let device = inner.clone().autodiff();
    let teacher = Trained::load(teacher_dir, &inner)?;
    if teacher.state.distilled {
        return Err(ModelError::AlreadyDistilled(teacher_dir.to_path_buf()));
    }
    let config = teacher.config.clone();
    let tc = &config.train;
    let images = config.model.use_images;
    let total = opts.max_steps.unwrap_or(2000);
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
    let mut optim = AdamWConfig::new()
        .with_weight_decay(tc.weight_decay as f32)
        .init();
    let bar = super::progress(opts.progress, total as u64, "distill", "steps");
    let mut state = teacher.state.clone();
    state.distilled = true;
    state.step = 0;
    state.losses.clear();
    let began = Instant::now();
    let (mut step, mut seen, mut running) = (0usize, 0usize, f64::NAN);
    let per_epoch = data.train.len().div_ceil(tc.batch_size.max(1));
    while step < total {
        let mut order = data.train.clone();
        shuffle(&mut order, opts.seed ^ (step / per_epoch.max(1)) as u64);
        for batch in data.windows.batches_in_order(order, tc.batch_size) {
            if step >= total {
                break;
            }
            let batch = batch?;
            let mut rng =
                SplitMix(opts.seed ^ (step as u64 + 1).wrapping_mul(0xA24B_AED4_963E_E407));
            let (latents, noise, target) =
                teacher_target(&teacher, &schedule, &batch, images, teacher_steps, &mut rng);
            let latents = latents.map(|l| l.autodiff());
            let pred = one_step(&student, &schedule, latents.as_ref(), noise.autodiff());
            let loss = (pred - target.autodiff()).powi_scalar(2).mean();
            let value = finite(&loss, "distillation", step)?;
            let grads = GradientsParams::from_grads(loss.backward(), &student);
            let lr = learning_rate(tc.lr, tc.warmup_steps.min(total / 10), total, step);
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
    bar.finish_and_clear();
    state.step = step;
    let windows_per_s = seen as f64 / began.elapsed().as_secs_f64().max(1e-9);
    let student = Trained {
        config: config.clone(),
        norm: teacher.norm.clone(),
        net: student.valid(),
        state,
    };
    let batches = fixed_batches(&data.windows, held_out, tc.eval_batches, tc.batch_size)?;
    let report = compare(
        &teacher,
        &student,
        &schedule,
        &batches,
        teacher_steps,
        step,
        windows_per_s,
    );
    student.save(out)?;
    let svg = curve::svg(
        &student.state.losses,
        "distillation MSE (student vs. teacher DDIM)",
    );
    crate::store::write_atomic(&out.join("loss.svg"), svg.as_bytes())
        .map_err(|e| ModelError::checkpoint(&out.join("loss.svg"), e))?;
    Ok(report)
}

/// The teacher's latents, the input noise and its DDIM result from that noise.
fn teacher_target(
    teacher: &Trained,
    schedule: &NoiseSchedule,
    batch: &Batch,
    images: bool,
    steps: usize,
    rng: &mut SplitMix,
) -> (Option<Tensor<3>>, Tensor<3>, Tensor<3>) {
    let inner = super::cpu();
    let inputs = teacher.norm.inputs(batch, images, &inner);
    let latents = teacher.net.encode(&inputs);
    let f = teacher.config.model.target;
    let noise = gaussian(rng, [batch.size, f, JOINT_COUNT], &inner);
    let target = ddim_from_latents(
        &teacher.net,
        schedule,
        latents.as_ref(),
        noise.clone(),
        steps,
    );
    (latents, noise, target)
}

/// Student vs. teacher vs. recorded, in radians, on the same noise.
fn compare(
    teacher: &Trained,
    student: &Trained,
    schedule: &NoiseSchedule,
    batches: &[Batch],
    teacher_steps: usize,
    steps: usize,
    windows_per_s: f64,
) -> DistillReport {
    let images = teacher.config.model.use_images;
    let (mut st, mut sr, mut tr, mut n) = (0.0, 0.0, 0.0, 0usize);
    for (i, b) in batches.iter().enumerate() {
        let mut rng = SplitMix(0xD157_1770 + i as u64);
        let (latents, noise, target) =
            teacher_target(teacher, schedule, b, images, teacher_steps, &mut rng);
        let s = student.radians(one_step(&student.net, schedule, latents.as_ref(), noise));
        let t = teacher.radians(target);
        let w = b.size as f64;
        st += mse(&s, &t) * w;
        sr += mse(&s, &b.target) * w;
        tr += mse(&t, &b.target) * w;
        n += b.size;
    }
    let c = n.max(1) as f64;
    let (st, sr, tr) = (st / c, sr / c, tr / c);
    DistillReport {
        steps,
        teacher_steps,
        windows: n,
        student_vs_teacher: st,
        student_vs_recorded: sr,
        teacher_vs_recorded: tr,
        ratio: st / tr.max(1e-12),
        windows_per_s,
    }
}
