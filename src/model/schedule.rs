//! The DDPM noise schedule (squared cosine) and deterministic DDIM sampling.
//!
//! Schedule arithmetic is done in `f64` on the host; tensors only see per-sample coefficients.

use burn::tensor::{Device, Tensor, TensorData};

/// `alpha_bar` of the squared-cosine schedule (Nichol & Dhariwal), as in diffusers.
#[derive(Debug, Clone)]
pub struct NoiseSchedule {
    /// Cumulative products of `1 - beta_t`, one per diffusion step.
    pub alphas_cumprod: Vec<f64>,
    /// DDIM clips its estimate of `x0` to `[-clip, clip]` (normalised units), as diffusers'
    /// `clip_sample` does: at the last steps `alpha_bar` is ~1e-9, so without it any error
    /// in the predicted noise is amplified ten-thousandfold.
    pub clip: Option<f64>,
    /// What the decoder's output is (see [`Prediction`]).
    pub prediction: Prediction,
}

/// How the decoder's output is read. Either way training minimises the MSE on the noise.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Prediction {
    /// The output is the noise itself.
    Epsilon,
    /// The output is the clean trajectory `x0`, and the noise is derived from it,
    /// `(x_t - sqrt(ab) x0) / sqrt(1 - ab)`. Near pure noise an epsilon network can express
    /// the trajectory only through a ~0.07-sized part of its output, which the first DDIM
    /// steps then divide by ~0.07; reading the output as `x0` removes that amplification.
    #[default]
    Sample,
}

impl NoiseSchedule {
    /// `steps` betas from the squared-cosine `alpha_bar`, each clipped at 0.999.
    pub fn squared_cosine(steps: usize) -> NoiseSchedule {
        let alpha_bar = |t: f64| {
            ((t + 0.008) / 1.008 * std::f64::consts::FRAC_PI_2)
                .cos()
                .powi(2)
        };
        let mut acc = 1.0;
        let alphas_cumprod = (0..steps)
            .map(|i| {
                let t1 = i as f64 / steps as f64;
                let t2 = (i + 1) as f64 / steps as f64;
                let beta = (1.0 - alpha_bar(t2) / alpha_bar(t1)).min(0.999);
                acc *= 1.0 - beta;
                acc
            })
            .collect();
        NoiseSchedule {
            alphas_cumprod,
            clip: None,
            prediction: Prediction::Epsilon,
        }
    }

    /// The schedule a model was configured with.
    pub fn for_model(m: &crate::model::ModelConfig) -> NoiseSchedule {
        let mut s = NoiseSchedule::squared_cosine(m.diffusion_steps);
        s.clip = (m.clip_sample > 0.0).then_some(m.clip_sample);
        s.prediction = m.prediction;
        s
    }

    /// The predicted noise, from the decoder's `output` for `x_t` at steps `t`.
    pub fn noise_from_output(&self, x_t: Tensor<3>, output: Tensor<3>, t: &[usize]) -> Tensor<3> {
        match self.prediction {
            Prediction::Epsilon => output,
            Prediction::Sample => {
                let device = x_t.device();
                let a = column(t.iter().map(|&t| self.alphas_cumprod[t].sqrt()), &device);
                let b = column(
                    t.iter()
                        .map(|&t| (1.0 - self.alphas_cumprod[t]).sqrt().max(1e-6)),
                    &device,
                );
                (x_t - output * a) / b
            }
        }
    }

    pub fn steps(&self) -> usize {
        self.alphas_cumprod.len()
    }

    /// `beta_t`, recovered from the cumulative products.
    pub fn beta(&self, t: usize) -> f64 {
        let prev = if t == 0 {
            1.0
        } else {
            self.alphas_cumprod[t - 1]
        };
        1.0 - self.alphas_cumprod[t] / prev
    }

    /// `alpha_bar` before step 0 is 1 (the clean sample).
    fn alpha_bar(&self, t: Option<usize>) -> f64 {
        t.map_or(1.0, |t| self.alphas_cumprod[t])
    }

    /// `x_t = sqrt(ab_t) x0 + sqrt(1 - ab_t) noise`, per sample of the batch (`x0`: `[B, F, J]`).
    pub fn add_noise(&self, x0: Tensor<3>, noise: Tensor<3>, t: &[usize]) -> Tensor<3> {
        let device = x0.device();
        let a = t.iter().map(|&t| self.alphas_cumprod[t].sqrt());
        let b = t.iter().map(|&t| (1.0 - self.alphas_cumprod[t]).sqrt());
        x0 * column(a, &device) + noise * column(b, &device)
    }

    /// DDIM's timesteps for `n` steps: `k * (T / n)` for `k = n-1 .. 0` (diffusers'
    /// "leading" spacing: 957, 924, ..., 0 for 30 of 1000). Starting below `T - 1` matters:
    /// there `alpha_bar` is ~1e-9 and the first `x0` estimate would amplify any error in the
    /// predicted noise ten-thousandfold; at 957 the factor is ~15.
    pub fn ddim_timesteps(&self, n: usize) -> Vec<usize> {
        let total = self.steps();
        let n = n.clamp(1, total);
        let stride = total / n;
        (0..n).rev().map(|k| k * stride).collect()
    }

    /// Deterministic DDIM (eta 0) from `x_t` at the first of `timesteps` down to `x0`;
    /// `eps(x, t)` predicts the noise.
    pub fn ddim(
        &self,
        mut x: Tensor<3>,
        timesteps: &[usize],
        mut eps: impl FnMut(Tensor<3>, usize) -> Tensor<3>,
    ) -> Tensor<3> {
        for (k, &t) in timesteps.iter().enumerate() {
            let prev = timesteps.get(k + 1).copied();
            let e = eps(x.clone(), t);
            x = self.ddim_step(x, e, t, prev);
        }
        x
    }

    /// One DDIM update from step `t` to step `prev` (`None` = the clean sample).
    pub fn ddim_step(
        &self,
        x: Tensor<3>,
        eps: Tensor<3>,
        t: usize,
        prev: Option<usize>,
    ) -> Tensor<3> {
        let ab = self.alpha_bar(Some(t));
        let ab_prev = self.alpha_bar(prev);
        let mut x0 = (x.clone() - eps.clone().mul_scalar((1.0 - ab).sqrt())).div_scalar(ab.sqrt());
        let mut eps = eps;
        if let Some(c) = self.clip {
            // Clip x0 and take the noise consistent with it, as diffusers does.
            x0 = x0.clamp(-c, c);
            eps = (x - x0.clone().mul_scalar(ab.sqrt())).div_scalar((1.0 - ab).sqrt());
        }
        x0.mul_scalar(ab_prev.sqrt()) + eps.mul_scalar((1.0 - ab_prev).sqrt())
    }
}

/// Per-sample scalars as a `[B, 1, 1]` tensor, for broadcasting over a batch.
fn column(values: impl Iterator<Item = f64>, device: &Device) -> Tensor<3> {
    let v: Vec<f32> = values.map(|v| v as f32).collect();
    let n = v.len();
    Tensor::from_data(TensorData::new(v, [n, 1, 1]), device)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn squared_cosine_falls_from_one_to_nearly_zero() {
        let s = NoiseSchedule::squared_cosine(1000);
        assert!(s.alphas_cumprod[0] > 0.9999 && s.alphas_cumprod[0] < 1.0);
        assert!(s.alphas_cumprod[999] < 1e-4);
        assert!(s.alphas_cumprod.windows(2).all(|w| w[1] < w[0]));
        assert!((0..1000).all(|t| s.beta(t) > 0.0 && s.beta(t) <= 0.999 + 1e-12));
    }

    #[test]
    fn ddim_timesteps_are_leading_spaced() {
        let s = NoiseSchedule::squared_cosine(1000);
        let ts = s.ddim_timesteps(30);
        assert_eq!(ts.len(), 30);
        assert_eq!((ts[0], ts[1], ts[29]), (957, 924, 0));
        assert!(ts.windows(2).all(|w| w[1] < w[0]));
        assert_eq!(s.ddim_timesteps(1), vec![0]);
        assert_eq!(s.ddim_timesteps(5000).len(), 1000);
    }
}
