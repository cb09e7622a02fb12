//! Batches of a config's shapes filled with noise, and weights unlike their initial values:
//! for benchmarks and for tests that need a batch or a network without a dataset.

use burn::module::{ModuleMapper, Param};
use burn::tensor::{Distribution, Tensor};

use super::config::Config;
use crate::joints::JOINT_COUNT;
use crate::recording::GameState;
use crate::rng::SplitMix;
use crate::window::Batch;

/// A batch of the config's shapes filled with noise; every frame distinct (no sharing), as
/// features for a frozen backbone.
pub fn batch(config: &Config, size: usize, images: bool, seed: u64) -> Batch {
    let m = &config.model;
    let mut rng = SplitMix(seed);
    let mut noise =
        |n: usize| -> Vec<f32> { (0..n).map(|_| rng.gaussian() as f32 * 0.3).collect() };
    let h = m.history;
    let side = m.image_size as usize;
    // A frozen backbone's model reads stored features, not pixels.
    let frozen = m.image_backbone == super::config::ImageBackbone::Frozen;
    let frames = if images && !frozen {
        size * m.image_history
    } else {
        0
    };
    let features = if images && frozen {
        size * m.image_history * m.frame_features()
    } else {
        0
    };
    Batch {
        size,
        joint_state: noise(size * h * JOINT_COUNT),
        joint_command_history: noise(size * h * JOINT_COUNT),
        orientation: noise(size * h * m.orientation.dims()),
        pad: vec![false; size * h],
        game_state: vec![GameState::Playing; size],
        images: (0..frames * side * side * 3)
            .map(|i| (i * 31 % 251) as u8)
            .collect(),
        features: noise(features),
        image_times_ns: (0..size * m.image_history)
            .map(|i| Some(i as i64))
            .collect(),
        target: noise(size * m.target * JOINT_COUNT),
        tick_time_ns: vec![0; size],
        positions: (0..size).map(|i| (i, 0)).collect(),
    }
}

/// Every parameter scaled by its own noise, and every vector (norm scales and shifts,
/// biases) shifted too, so no two norms are alike: as initialised, every norm is the
/// identity and swapping two would go unseen. Weight matrices keep their scale (shifting
/// them would blow up the activations through ResNet-18).
pub struct Jitter;

impl ModuleMapper for Jitter {
    fn map_float<const D: usize>(&mut self, p: Param<Tensor<D>>) -> Param<Tensor<D>> {
        p.map(|t| {
            let noise = |t: &Tensor<D>| t.random_like(Distribution::Normal(0.0, 1.0));
            let scaled = t.clone() * noise(&t).mul_scalar(0.2).add_scalar(1.0);
            if D == 1 {
                scaled + noise(&t).mul_scalar(0.05)
            } else {
                scaled
            }
        })
    }
}
