//! Sampling trajectories: DDIM from noise for a teacher, one decoder pass for a distilled
//! student, and the comparisons against the recorded future and a zero-order hold.

use burn::tensor::{Device, Tensor};

use super::checkpoint::Trained;
use crate::joints::JOINT_COUNT;
use crate::model::diffusion::noise::gaussian;
use crate::model::diffusion::schedule::NoiseSchedule;
use crate::model::kernels::host::host;
use crate::model::network::net::SoccerDiffusion;
use crate::model::ModelError;
use crate::rng::SplitMix;
use crate::window::{spread, Batch, Window, Windows};

/// Deterministic DDIM with `steps` steps from `noise` (`[B, F, 20]`, normalised units), on
/// latents encoded once (distillation shares them between teacher and student).
pub fn ddim_from_latents(
    net: &SoccerDiffusion,
    schedule: &NoiseSchedule,
    latents: Option<&Tensor<3>>,
    noise: Tensor<3>,
    steps: usize,
) -> Tensor<3> {
    ddim_eta_from_latents(net, schedule, latents, noise, steps, 0.0, &mut SplitMix(0))
}

/// DDIM at stochasticity `eta`, its fresh noise drawn from `rng`.
pub fn ddim_eta_from_latents(
    net: &SoccerDiffusion,
    schedule: &NoiseSchedule,
    latents: Option<&Tensor<3>>,
    noise: Tensor<3>,
    steps: usize,
    eta: f64,
    rng: &mut SplitMix,
) -> Tensor<3> {
    let [b, _, _] = noise.dims();
    let memory = net.memory(latents);
    ddim_with(schedule, noise, steps, eta, rng, |x, t| {
        net.decode_with(&memory, x, &vec![t; b])
    })
}

/// DDIM at stochasticity `eta` where `decode(x, t)` is the network's output for `x` at step
/// `t` (whichever implementation of the network computes it).
pub fn ddim_with(
    schedule: &NoiseSchedule,
    noise: Tensor<3>,
    steps: usize,
    eta: f64,
    rng: &mut SplitMix,
    mut decode: impl FnMut(Tensor<3>, usize) -> Tensor<3>,
) -> Tensor<3> {
    let [b, _, _] = noise.dims();
    let ts = schedule.ddim_timesteps(steps);
    schedule.ddim_eta(noise, &ts, eta, rng, |x, t| {
        let out = decode(x.clone(), t);
        schedule.noise_from_output(x, out, &vec![t; b])
    })
}

/// The distilled student's single pass: noise at the last diffusion step straight to `x0`.
pub fn one_step(
    net: &SoccerDiffusion,
    schedule: &NoiseSchedule,
    latents: Option<&Tensor<3>>,
    noise: Tensor<3>,
) -> Tensor<3> {
    let [b, _, _] = noise.dims();
    net.decode(latents, noise, &vec![schedule.steps() - 1; b])
}

impl Trained {
    /// Steps a sample of this model uses when asked for `steps` (a student always uses one).
    pub fn steps_for(&self, steps: Option<usize>) -> usize {
        if self.state.distilled {
            1
        } else {
            steps.unwrap_or(self.config.model.sample_steps).max(1)
        }
    }

    /// Sampled trajectories for a batch, in radians: `[B * F * 20]`, time-major per window.
    pub fn sample_batch(
        &self,
        batch: &Batch,
        steps: Option<usize>,
        seed: u64,
        device: &Device,
    ) -> Vec<f32> {
        let schedule = NoiseSchedule::for_model(&self.config.model);
        let inputs = self
            .norm
            .inputs(batch, self.config.model.use_images, device);
        let mut rng = SplitMix(seed);
        let noise = gaussian(
            &mut rng,
            [batch.size, self.config.model.target, JOINT_COUNT],
            device,
        );
        let latents = self.net.encode(&inputs);
        let steps = self.steps_for(steps);
        let x = self.denoise(&schedule, latents.as_ref(), noise, steps, &mut rng);
        self.radians(x)
    }

    /// `n` samples of one window, each from its own noise: `[n * F * 20]` radians.
    pub fn samples_of(
        &self,
        window: &Window,
        n: usize,
        steps: Option<usize>,
        seed: u64,
        device: &Device,
    ) -> Vec<f32> {
        let copies = vec![window.clone(); n.max(1)];
        self.sample_batch(&Batch::stack(&copies), steps, seed, device)
    }

    /// The model's way from noise to a trajectory: one pass for a student, `steps` DDIM steps
    /// at the config's `sample_eta` for a teacher (normalised units; `rng` draws the fresh
    /// noise of a stochastic DDIM).
    pub fn denoise(
        &self,
        schedule: &NoiseSchedule,
        latents: Option<&Tensor<3>>,
        noise: Tensor<3>,
        steps: usize,
        rng: &mut SplitMix,
    ) -> Tensor<3> {
        let [b, _, _] = noise.dims();
        let memory = self.net.memory(latents);
        self.denoise_with(schedule, noise, steps, rng, |x, t| {
            self.net.decode_with(&memory, x, &vec![t; b])
        })
    }

    /// `denoise` where `decode(x, t)` is the network's output for `x` at step `t`.
    pub fn denoise_with(
        &self,
        schedule: &NoiseSchedule,
        noise: Tensor<3>,
        steps: usize,
        rng: &mut SplitMix,
        mut decode: impl FnMut(Tensor<3>, usize) -> Tensor<3>,
    ) -> Tensor<3> {
        if self.state.distilled {
            // The student: noise at the last diffusion step straight to the trajectory.
            decode(noise, schedule.steps() - 1)
        } else {
            let eta = self.config.model.sample_eta;
            ddim_with(schedule, noise, steps, eta, rng, decode)
        }
    }

    /// A normalised trajectory on the host, in radians wrapped to (-pi, pi].
    pub fn radians(&self, x: Tensor<3>) -> Vec<f32> {
        let mut out = host(x);
        self.norm.command.invert(&mut out);
        out.iter_mut().for_each(|v| *v = wrap_angle(*v));
        out
    }
}

/// An angle in (-pi, pi].
pub fn wrap_angle(a: f32) -> f32 {
    use std::f32::consts::PI;
    let w = a - 2.0 * PI * ((a + PI) / (2.0 * PI)).floor();
    if w <= -PI {
        w + 2.0 * PI
    } else {
        w
    }
}

/// Mean squared difference of two equally long arrays.
pub fn mse(a: &[f32], b: &[f32]) -> f64 {
    let n = a.len().min(b.len()).max(1);
    a.iter()
        .zip(b)
        .map(|(x, y)| ((x - y) as f64).powi(2))
        .sum::<f64>()
        / n as f64
}

/// The zero-order-hold baseline: every future step repeats the last commanded position.
pub fn hold_prediction(batch: &Batch, target: usize) -> Vec<f32> {
    let h = batch.pad.len() / batch.size.max(1);
    let mut out = Vec::with_capacity(batch.size * target * JOINT_COUNT);
    for w in 0..batch.size {
        let last =
            &batch.joint_command_history[(w * h + h - 1) * JOINT_COUNT..(w * h + h) * JOINT_COUNT];
        for _ in 0..target {
            out.extend_from_slice(last);
        }
    }
    out
}

/// Sampled trajectory vs. recorded future, and zero-order hold vs. recorded future (MSE, rad²).
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct SampleScore {
    pub windows: usize,
    pub sample_mse: f64,
    pub hold_mse: f64,
}

/// Score a model's samples on up to `n` windows of `indices`, evenly spread.
pub fn score(
    trained: &Trained,
    windows: &Windows,
    indices: &[usize],
    n: usize,
    steps: Option<usize>,
    device: &Device,
) -> Result<SampleScore, crate::model::ModelError> {
    let batches = super::sample::fixed_batches(windows, indices, n.div_ceil(32), 32)?;
    let (mut s, mut h, mut count) = (0.0, 0.0, 0usize);
    for (i, b) in batches.iter().enumerate() {
        let pred = trained.sample_batch(b, steps, 1000 + i as u64, device);
        s += mse(&pred, &b.target) * b.size as f64;
        h += mse(&hold_prediction(b, trained.config.model.target), &b.target) * b.size as f64;
        count += b.size;
    }
    let c = count.max(1) as f64;
    Ok(SampleScore {
        windows: count,
        sample_mse: s / c,
        hold_mse: h / c,
    })
}

/// Evenly spread windows of `indices`, `count` batches of `size`.
pub fn fixed_batches(
    windows: &Windows,
    indices: &[usize],
    count: usize,
    size: usize,
) -> Result<Vec<Batch>, ModelError> {
    spread(indices, count * size)
        .chunks(size.max(1))
        .map(|c| windows.batch(c).map_err(ModelError::from))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn angles_wrap_into_minus_pi_pi() {
        use std::f32::consts::PI;
        assert!((wrap_angle(PI) - PI).abs() < 1e-6);
        assert!((wrap_angle(-PI) - PI).abs() < 1e-6);
        assert!((wrap_angle(3.0 * PI / 2.0) + PI / 2.0).abs() < 1e-5);
        assert_eq!(wrap_angle(0.5), 0.5);
    }
}
