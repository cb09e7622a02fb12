//! The noise a diffusion step adds: drawn on the host from a seeded stream, so that runs
//! are reproducible and a trainer, a sampler and a test draw the same noise.

use burn::tensor::{Device, Tensor};

use crate::joints::JOINT_COUNT;
use crate::model::kernels::host::tensor3;
use crate::rng::SplitMix;

/// Diffusion steps and noise for one batch, from `rng` (host-side, so runs are reproducible).
pub fn draw_noise(
    rng: &mut SplitMix,
    batch: usize,
    target: usize,
    steps: usize,
    device: &Device,
) -> (Vec<usize>, Tensor<3>) {
    let t: Vec<usize> = (0..batch)
        .map(|_| rng.below(steps as u64) as usize)
        .collect();
    let noise = gaussian(rng, [batch, target, JOINT_COUNT], device);
    (t, noise)
}

/// A standard-normal tensor from `rng`.
pub fn gaussian(rng: &mut SplitMix, shape: [usize; 3], device: &Device) -> Tensor<3> {
    let n = shape.iter().product();
    let v: Vec<f32> = (0..n).map(|_| rng.gaussian() as f32).collect();
    tensor3(v, shape, device)
}
