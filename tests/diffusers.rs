//! Our diffusion against an independent implementation: Hugging Face diffusers'
//! `DDPMScheduler` (squared cosine, 1000 steps) and `DDIMScheduler` (30 steps), in the torch
//! venv of the PyTorch reference. Same schedule, same noising, and the same DDIM path from
//! the same noise under the same fixed decoder, for the noise and the sample predictions
//! (`tests/python/check_diffusers.py`).

use crate::common;

use burn::tensor::Tensor;
use serde_json::json;
use soccerdata::model::{cpu, ddim_with, gaussian, host, NoiseSchedule, Prediction};
use soccerdata::rng::SplitMix;

const SHAPE: [usize; 3] = [2, 10, 20];
const STEPS: usize = 30;

/// The decoder both sides run: `tanh(0.7 x + 0.3 t / 1000)`.
fn decoder(x: Tensor<3>, t: usize) -> Tensor<3> {
    x.mul_scalar(0.7).add_scalar(0.3 * t as f64 / 1000.0).tanh()
}

#[test]
fn our_schedule_noising_and_ddim_are_diffusers() {
    let d = cpu();
    let mut rng = SplitMix(7);
    let noise = gaussian(&mut rng, SHAPE, &d);
    let x0 = gaussian(&mut rng, SHAPE, &d).mul_scalar(0.5);
    let eps = gaussian(&mut rng, SHAPE, &d);
    let base = NoiseSchedule::squared_cosine(1000);
    let t = [3usize, 957];
    let noisy = base.add_noise(x0.clone(), eps.clone(), &t);
    let ddim: Vec<_> = [
        (Prediction::Epsilon, None),
        (Prediction::Epsilon, Some(1.0)),
        (Prediction::Sample, Some(1.0)),
    ]
    .into_iter()
    .map(|(prediction, clip)| {
        let mut s = base.clone();
        s.prediction = prediction;
        s.clip = clip;
        let ours = ddim_with(&s, noise.clone(), STEPS, 0.0, &mut SplitMix(0), decoder);
        json!({
            "prediction": match prediction {
                Prediction::Epsilon => "epsilon",
                Prediction::Sample => "sample",
            },
            "clip": clip,
            "timesteps": s.ddim_timesteps(STEPS),
            "ours": host(ours),
        })
    })
    .collect();
    let cases = json!({
        "shape": SHAPE,
        "steps": STEPS,
        "alphas_cumprod": base.alphas_cumprod,
        "noise": host(noise),
        "x0": host(x0),
        "eps": host(eps),
        "t": t,
        "add_noise": host(noisy),
        "ddim": ddim,
    });
    let dir = common::scratch("diffusers");
    let path = dir.join("cases.json");
    std::fs::write(&path, cases.to_string()).unwrap();
    // The script fails (printing the differences) beyond f32 rounding: 1e-6 on the
    // schedule (diffusers keeps it in f32, ours in f64), 1e-5 on noising, 1e-4 after
    // thirty DDIM steps on each side.
    common::torch_python("check_diffusers.py", &[path.as_os_str()]);
}
