//! A training batch's gradients, computed in two halves side by side.
//!
//! burn's backward pass walks its graph on one thread, and its element-wise ops (norms,
//! softmax, GELU, the adds of the residuals, and all of their gradients) run on one core:
//! only the larger multiplies use the second. A training step of sd-default at batch 16
//! kept 1.36 of the 2 cores busy. Two halves of the batch, each through its own fork of the
//! weights (an autodiff graph of its own, as a data-parallel replica), keep both busy;
//! their gradients add up to the batch's.

use std::ops::Range;

use burn::module::Module;
use burn::optim::{GradientsAccumulator, GradientsParams};
use burn::tensor::{Device, Tensor};

use crate::model::network::layers::{next_seed, with_dropout_stream};
use crate::model::network::net::SoccerDiffusion;

/// Batches smaller than this run whole: a half of one or two windows saves less than a
/// second graph costs.
pub const SPLIT_FROM: usize = 4;

/// The loss of a batch of `size` windows and its gradients for `net`'s parameters.
/// `loss(net, range)` is the loss of windows `range` as its share of the batch's loss (the
/// shares of a batch's parts add up to its loss). With `split`, and at least
/// [`SPLIT_FROM`] windows, the two halves run side by side, each drawing its dropout masks
/// from a stream of its own seeded in a fixed order, so a seed still repeats a run.
pub fn gradients(
    net: &SoccerDiffusion,
    size: usize,
    split: bool,
    device: &Device,
    loss: impl Fn(&SoccerDiffusion, Range<usize>) -> Tensor<1> + Sync,
) -> (f64, GradientsParams) {
    let run = |net: &SoccerDiffusion, range: Range<usize>| {
        let l = loss(net, range);
        let value = l.clone().into_scalar::<f32>() as f64;
        (value, GradientsParams::from_grads(l.backward(), net))
    };
    if !split || size < SPLIT_FROM {
        return run(net, 0..size);
    }
    let half = |seed: u64, range: Range<usize>| {
        with_dropout_stream(seed, || run(&net.clone().fork(device), range))
    };
    let seeds = [next_seed(device), next_seed(device)];
    let mid = size / 2;
    let ((va, ga), (vb, gb)) = rayon::join(|| half(seeds[0], 0..mid), || half(seeds[1], mid..size));
    let mut sum = GradientsAccumulator::<SoccerDiffusion>::new();
    sum.accumulate(net, ga);
    sum.accumulate(net, gb);
    (va + vb, sum.grads())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::diffusion::schedule::NoiseSchedule;
    use crate::model::network::config::Config;
    use crate::model::network::inputs::Normalization;
    use crate::model::training::train::Noised;
    use crate::rng::SplitMix;

    /// Without dropout the halves' loss and gradients are the whole batch's, to rounding.
    #[test]
    fn the_halves_add_up_to_the_whole_batch() {
        let mut config = Config::preset("tiny").expect("a preset");
        config.model.dropout = 0.0;
        let device = Device::flex().autodiff();
        device.seed(5);
        let net = SoccerDiffusion::new(&config.model, &device);
        let norm = Normalization::identity(config.model.orientation.dims());
        let schedule = NoiseSchedule::for_model(&config.model);
        let batch = crate::model::synthetic_batch(&config, 6, false, 3);
        let noised = Noised::new(&norm, &schedule, &batch, false, &mut SplitMix(1), &device);
        let loss = |net: &SoccerDiffusion, r: Range<usize>| noised.loss(net, r);
        let (whole, mut gw) = gradients(&net, 6, false, &device, loss);
        let (halves, mut gh) = gradients(&net, 6, true, &device, loss);
        assert!(
            (whole - halves).abs() < 1e-5 * whole.abs().max(1.0),
            "{whole} {halves}"
        );
        let mut ids = vec![
            net.traj_out.weight.id,
            net.decoder.layers[0].pwff.linear_inner.weight.id,
        ];
        ids.extend(net.joints.iter().map(|e| e.embed.weight.id));
        assert_eq!(ids.len(), 3, "tiny has a joint-state encoder");
        for id in ids {
            let (w, h) = (gw.remove::<2>(id), gh.remove::<2>(id));
            let (Some(w), Some(h)) = (w, h) else {
                panic!("a gradient is missing");
            };
            let scale: f32 = w.clone().abs().max().into_scalar();
            let diff: f32 = (w - h).abs().max().into_scalar();
            assert!(diff <= 1e-4 * scale.max(1e-6), "{diff} of {scale}");
        }
    }
}
