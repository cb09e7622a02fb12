//! The DDPM noise schedule (squared cosine) and deterministic DDIM sampling.
//!
//! Schedule arithmetic is done in `f64` on the host; tensors only see per-sample coefficients.

use burn::tensor::{Device, Tensor, TensorData};

use super::noise::gaussian;
use crate::rng::SplitMix;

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
    /// How each diffusion step's error counts in the loss (see [`Weighting`]).
    pub weighting: Weighting,
    /// The cap of the min-SNR weightings.
    pub snr_gamma: f64,
}

/// How the decoder's output is read, and so what training regresses it on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Prediction {
    /// The output is the noise itself (the paper's objective: MSE on the noise).
    #[default]
    Epsilon,
    /// The output is the clean trajectory `x0` (MSE on `x0`); the sampler derives the noise
    /// from it, `(x_t - sqrt(ab) x0) / sqrt(1 - ab)`.
    Sample,
}

impl Prediction {
    /// The weighting measured best with this prediction (docs/model.md): the paper's plain
    /// MSE on the noise; truncated min-SNR on the sample.
    pub fn default_weighting(self) -> Weighting {
        match self {
            Prediction::Epsilon => Weighting::Plain,
            Prediction::Sample => Weighting::TruncatedMinSnr,
        }
    }
}

/// Per-step weights of the loss, as functions of the signal-to-noise ratio
/// `SNR(t) = ab / (1 - ab)`. Since `|eps_hat - eps|^2 = SNR |x0_hat - x0|^2`, a weighting is
/// written for each prediction so that both name the same objective.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Weighting {
    /// Unweighted MSE on what the network predicts (the noise or `x0`): DDPM's "simple" loss.
    #[default]
    Plain,
    /// Min-SNR-gamma (Hang et al. 2023): `min(SNR, gamma) / SNR` on the noise,
    /// `min(SNR, gamma)` on `x0`. Low-noise steps stop dominating; high-noise ones count less.
    MinSnr,
    /// Min-SNR-gamma with the truncated-SNR floor of progressive distillation (Salimans & Ho
    /// 2022): `clamp(SNR, 1, gamma)` on `x0` (`clamp(SNR, 1, gamma) / SNR` on the noise), so
    /// the high-noise steps, where a sample commits to a mode, keep weight 1 on `x0`.
    TruncatedMinSnr,
}

impl Weighting {
    /// The loss weight of a step with signal-to-noise ratio `snr` under `prediction`, with
    /// the min-SNR cap `gamma`.
    pub fn weight(self, prediction: Prediction, snr: f64, gamma: f64) -> f64 {
        // Each rule as a weight on the x0 error; on the noise error it is divided by SNR.
        let on_x0 = match self {
            Weighting::Plain => {
                return 1.0;
            }
            Weighting::MinSnr => snr.min(gamma),
            Weighting::TruncatedMinSnr => snr.clamp(1.0, gamma.max(1.0)),
        };
        match prediction {
            Prediction::Sample => on_x0,
            Prediction::Epsilon => on_x0 / snr.max(f64::MIN_POSITIVE),
        }
    }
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
            weighting: Weighting::Plain,
            snr_gamma: 5.0,
        }
    }

    /// The signal-to-noise ratio `ab / (1 - ab)` at step `t`.
    pub fn snr(&self, t: usize) -> f64 {
        let ab = self.alphas_cumprod[t];
        ab / (1.0 - ab)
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
        x: Tensor<3>,
        timesteps: &[usize],
        eps: impl FnMut(Tensor<3>, usize) -> Tensor<3>,
    ) -> Tensor<3> {
        self.ddim_eta(x, timesteps, 0.0, &mut SplitMix(0), eps)
    }

    /// DDIM with stochasticity `eta` (Song et al. 2021, eq. 16): 0 is the deterministic
    /// sampler, 1 the DDPM posterior's variance at each step; the fresh noise comes from
    /// `rng`.
    pub fn ddim_eta(
        &self,
        mut x: Tensor<3>,
        timesteps: &[usize],
        eta: f64,
        rng: &mut SplitMix,
        mut eps: impl FnMut(Tensor<3>, usize) -> Tensor<3>,
    ) -> Tensor<3> {
        for (k, &t) in timesteps.iter().enumerate() {
            let prev = timesteps.get(k + 1).copied();
            let e = eps(x.clone(), t);
            let sigma = self.ddim_sigma(t, prev, eta);
            let fresh = (sigma > 0.0).then(|| gaussian(rng, x.dims(), &x.device()));
            x = self.ddim_step_with(x, e, t, prev, sigma, fresh);
        }
        x
    }

    /// The standard deviation of the fresh noise of a DDIM step at stochasticity `eta`.
    fn ddim_sigma(&self, t: usize, prev: Option<usize>, eta: f64) -> f64 {
        let (ab, ab_prev) = (self.alpha_bar(Some(t)), self.alpha_bar(prev));
        eta * ((1.0 - ab_prev) / (1.0 - ab)).sqrt() * (1.0 - ab / ab_prev).max(0.0).sqrt()
    }

    /// One deterministic DDIM update from step `t` to step `prev` (`None` = the clean sample).
    pub fn ddim_step(
        &self,
        x: Tensor<3>,
        eps: Tensor<3>,
        t: usize,
        prev: Option<usize>,
    ) -> Tensor<3> {
        self.ddim_step_with(x, eps, t, prev, 0.0, None)
    }

    /// A DDIM update that adds `sigma * fresh` and takes that much variance off the
    /// direction towards `x_t`.
    fn ddim_step_with(
        &self,
        x: Tensor<3>,
        eps: Tensor<3>,
        t: usize,
        prev: Option<usize>,
        sigma: f64,
        fresh: Option<Tensor<3>>,
    ) -> Tensor<3> {
        let ab = self.alpha_bar(Some(t));
        let ab_prev = self.alpha_bar(prev);
        let mut x0 = (x.clone() - eps.clone().mul_scalar((1.0 - ab).sqrt())).div_scalar(ab.sqrt());
        let mut eps = eps;
        if let Some(c) = self.clip {
            // Clip x0 and take the noise consistent with it: diffusers' DDIM with
            // `use_clipped_model_output` (its default keeps the model's noise; the two
            // part where the clip bites, `tests/diffusers.rs`).
            x0 = x0.clamp(-c, c);
            eps = (x - x0.clone().mul_scalar(ab.sqrt())).div_scalar((1.0 - ab).sqrt());
        }
        let direction = (1.0 - ab_prev - sigma * sigma).max(0.0).sqrt();
        let out = x0.mul_scalar(ab_prev.sqrt()) + eps.mul_scalar(direction);
        match fresh {
            Some(z) => out + z.mul_scalar(sigma),
            None => out,
        }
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

    /// Without the beta clip, the cumulative product telescopes to the closed form
    /// `f((t + 1) / T) / f(0)`, `f(s) = cos^2((s + 0.008) / 1.008 * pi / 2)`; the clip at
    /// 0.999 touches only the last step.
    #[test]
    fn alpha_bar_is_the_squared_cosine_closed_form() {
        let s = NoiseSchedule::squared_cosine(1000);
        let f = |x: f64| {
            ((x + 0.008) / 1.008 * std::f64::consts::FRAC_PI_2)
                .cos()
                .powi(2)
        };
        for t in [0usize, 1, 100, 500, 900, 957, 990, 998] {
            let want = f((t + 1) as f64 / 1000.0) / f(0.0);
            let got = s.alphas_cumprod[t];
            assert!(
                (got - want).abs() <= 1e-12 * want.max(1e-3),
                "t {t}: {got} vs {want}"
            );
        }
        // Values printed by an independent evaluation of the same closed form (Python).
        assert!((s.alphas_cumprod[500] - 0.4922851724488026).abs() < 1e-12);
        assert!((s.alphas_cumprod[957] - 0.004278234189190182).abs() < 1e-14);
        assert!(
            (s.beta(999) - 0.999).abs() < 1e-12,
            "the last beta is clipped"
        );
    }

    /// diffusers' DDIMScheduler, `timestep_spacing="leading"`, 30 of 1000 steps:
    /// `(arange(30) * (1000 // 30))[::-1]`.
    #[test]
    fn ddim_timesteps_are_diffusers_leading_list() {
        let s = NoiseSchedule::squared_cosine(1000);
        let published = [
            957, 924, 891, 858, 825, 792, 759, 726, 693, 660, 627, 594, 561, 528, 495, 462, 429,
            396, 363, 330, 297, 264, 231, 198, 165, 132, 99, 66, 33, 0,
        ];
        assert_eq!(s.ddim_timesteps(30), published);
        assert_eq!(s.ddim_timesteps(1), vec![0]);
        assert_eq!(s.ddim_timesteps(5000).len(), 1000);
    }

    /// One step from 957 to 924 for a fixed model output, against values computed by hand
    /// (in Python, from the closed-form alpha-bar): with and without the `x0` clip.
    /// At eta 1 a one-step DDIM update adds the DDPM posterior's variance,
    /// `beta_t (1 - ab_{t-1}) / (1 - ab_t)`; at eta 0 none.
    #[test]
    fn ddim_at_eta_one_has_the_ddpm_posterior_variance() {
        let s = NoiseSchedule::squared_cosine(1000);
        for t in [1usize, 10, 500, 999] {
            let (ab, ab_prev) = (s.alphas_cumprod[t], s.alphas_cumprod[t - 1]);
            let posterior = s.beta(t) * (1.0 - ab_prev) / (1.0 - ab);
            let sigma = s.ddim_sigma(t, Some(t - 1), 1.0);
            assert!(
                (sigma * sigma - posterior).abs() <= 1e-9 * posterior.max(1e-12),
                "t {t}"
            );
            assert_eq!(s.ddim_sigma(t, Some(t - 1), 0.0), 0.0);
        }
        // The last step lands on the clean sample: nothing is added there.
        assert_eq!(s.ddim_sigma(3, None, 1.0), 0.0);
    }

    #[test]
    fn one_ddim_step_matches_hand_computed_values() {
        let d = crate::model::cpu();
        let one = |v: f32| Tensor::<3>::from_data(TensorData::new(vec![v], [1, 1, 1]), &d);
        let value = |t: Tensor<3>| t.into_data().try_to_vec::<f32>().unwrap()[0] as f64;
        let mut s = NoiseSchedule::squared_cosine(1000);
        let free = value(s.ddim_step(one(0.3), one(-0.2), 957, Some(924)));
        assert!((free - 0.692063191920955).abs() < 1e-5, "{free}");
        s.clip = Some(1.0);
        let clipped = value(s.ddim_step(one(0.3), one(-0.2), 957, Some(924)));
        assert!((clipped - 0.3501090262179844).abs() < 1e-5, "{clipped}");
        // The last step lands on the (clipped) x0 estimate itself.
        let last = value(s.ddim_step(one(0.3), one(-0.2), 957, None));
        assert!((last - 1.0).abs() < 1e-5, "{last}");
    }

    #[test]
    fn weightings_agree_between_noise_and_x0() {
        let (e, x) = (Prediction::Epsilon, Prediction::Sample);
        for snr in [1e-4, 0.3, 1.0, 4.0, 50.0] {
            assert_eq!(Weighting::Plain.weight(e, snr, 5.0), 1.0);
            assert_eq!(Weighting::Plain.weight(x, snr, 5.0), 1.0);
            // The same objective either way: w_eps * |eps err|^2 = w_x0 * |x0 err|^2.
            for w in [Weighting::MinSnr, Weighting::TruncatedMinSnr] {
                let (we, wx) = (w.weight(e, snr, 5.0), w.weight(x, snr, 5.0));
                assert!(
                    (we * snr - wx).abs() < 1e-12 * wx.max(1.0),
                    "{w:?} at {snr}"
                );
            }
        }
        // Min-SNR-5 on the noise is 1 wherever SNR <= 5, never 1/SNR.
        assert_eq!(Weighting::MinSnr.weight(e, 1e-4, 5.0), 1.0);
        assert!((Weighting::MinSnr.weight(e, 50.0, 5.0) - 0.1).abs() < 1e-12);
        assert_eq!(Weighting::TruncatedMinSnr.weight(x, 1e-4, 5.0), 1.0);
        assert_eq!(Weighting::TruncatedMinSnr.weight(x, 50.0, 5.0), 5.0);
    }
}
