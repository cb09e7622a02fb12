//! From window batches to model tensors: normalisation statistics (fitted on the training
//! split, saved with the model) and the upload of a [`Batch`], frames deduplicated.

use std::collections::HashMap;

use burn::tensor::{Device, Tensor, TensorData};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::net::{FrameInput, Inputs};
use crate::joints::JOINT_COUNT;
use crate::model::kernels::host::tensor3;
use crate::model::ModelError;
use crate::recording::GameState;
use crate::store::Dataset;
use crate::window::Batch;

/// ImageNet channel statistics, as torchvision's ResNet expects.
const IMAGENET_MEAN: [f32; 3] = [0.485, 0.456, 0.406];
const IMAGENET_STD: [f32; 3] = [0.229, 0.224, 0.225];

/// Smallest half-range (radians), so a joint that barely moves in training is not blown up
/// when it moves later.
const MIN_HALF_RANGE: f32 = 0.05;

/// Each fitted range is widened by this fraction of its half-range on either side, so the
/// training data fills [-1/1.1, 1/1.1] and the sampler's clip at 1 still lets the model go
/// a little past anything it saw.
pub const MARGIN: f32 = 0.1;

/// A per-dimension affine map, `(x - center) / scale`. Fitted as min-max to [-1, 1], as
/// Diffusion Policy does, so DDIM can clip its `x0` estimate to [-1, 1] exactly.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Stat {
    pub center: Vec<f32>,
    pub scale: Vec<f32>,
}

impl Stat {
    /// The range of the rows of `data` (`dims` values a row) mapped onto [-1, 1], widened
    /// by [`MARGIN`].
    fn fit(data: &[f32], dims: usize) -> Stat {
        let mut lo = vec![f32::INFINITY; dims];
        let mut hi = vec![f32::NEG_INFINITY; dims];
        for row in data.chunks_exact(dims) {
            for (d, &v) in row.iter().enumerate() {
                lo[d] = lo[d].min(v);
                hi[d] = hi[d].max(v);
            }
        }
        let center = (0..dims).map(|d| (lo[d] + hi[d]) / 2.0).collect();
        let scale = (0..dims)
            .map(|d| ((hi[d] - lo[d]) / 2.0 * (1.0 + MARGIN)).max(MIN_HALF_RANGE))
            .collect();
        Stat { center, scale }
    }

    fn identity(dims: usize) -> Stat {
        Stat {
            center: vec![0.0; dims],
            scale: vec![1.0; dims],
        }
    }

    /// Normalise rows in place.
    pub fn apply(&self, data: &mut [f32]) {
        let dims = self.center.len();
        for row in data.chunks_exact_mut(dims) {
            for ((v, m), s) in row.iter_mut().zip(&self.center).zip(&self.scale) {
                *v = (*v - m) / s;
            }
        }
    }

    /// Undo [`apply`](Self::apply).
    pub fn invert(&self, data: &mut [f32]) {
        let dims = self.center.len();
        for row in data.chunks_exact_mut(dims) {
            for ((v, m), s) in row.iter_mut().zip(&self.center).zip(&self.scale) {
                *v = *v * s + m;
            }
        }
    }
}

/// The statistics a model was trained with; joint commands share one set for history and
/// target, so the trajectory is predicted in the same units it is conditioned on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Normalization {
    pub joint_state: Stat,
    pub command: Stat,
    pub rotation: Stat,
}

impl Normalization {
    /// No-op statistics (tests, synthetic tasks).
    pub fn identity(rotation_dims: usize) -> Normalization {
        Normalization {
            joint_state: Stat::identity(JOINT_COUNT),
            command: Stat::identity(JOINT_COUNT),
            rotation: Stat::identity(rotation_dims),
        }
    }

    /// Fit on every tick of the given recordings of `dataset` (the training split): every
    /// joint state and command a training window can hold, no subsample that might miss a
    /// stand-up or a kick. The ranges are widened by `MARGIN` (10%) on each side.
    pub fn fit(
        dataset: &Dataset,
        recordings: &[usize],
        rotation_dims: usize,
    ) -> Result<Normalization, ModelError> {
        let (mut js, mut cs) = (Vec::new(), Vec::new());
        for &r in recordings {
            let ticks = &dataset.recordings()[r].ticks;
            for (s, c) in ticks.joint_state.iter().zip(&ticks.joint_command) {
                js.extend(s.iter().map(|&v| v as f32));
                cs.extend(c.iter().map(|&v| v as f32));
            }
        }
        if js.is_empty() {
            return Err(ModelError::NoTicks {
                dataset: dataset.path().to_path_buf(),
            });
        }
        Ok(Normalization {
            joint_state: Stat::fit(&js, JOINT_COUNT),
            command: Stat::fit(&cs, JOINT_COUNT),
            // Every orientation form is bounded and already O(1); its spread on flat ground
            // is tiny, so standardising it would turn a stumble into a 50-sigma input.
            rotation: Stat::identity(rotation_dims),
        })
    }

    /// The fraction of the commands of `recordings` that normalise beyond `clip` (the
    /// sampler's `x0` clip): what a model with these statistics can never produce there.
    /// `None` when there are none or the clip is off.
    pub fn beyond_clip(&self, dataset: &Dataset, recordings: &[usize], clip: f64) -> Option<f64> {
        if clip <= 0.0 {
            return None;
        }
        let (mut beyond, mut total) = (0usize, 0usize);
        for &r in recordings {
            for c in &dataset.recordings()[r].ticks.joint_command {
                for (j, &v) in c.iter().enumerate() {
                    let n = (v as f32 - self.command.center[j]) / self.command.scale[j];
                    beyond += usize::from(n.abs() as f64 > clip);
                    total += 1;
                }
            }
        }
        (total > 0).then(|| beyond as f64 / total as f64)
    }

    /// Upload a batch, normalised; `images` decides whether frames are sent: as pixels,
    /// or as the stored features the batch carries instead (a frozen backbone's).
    pub fn inputs(&self, b: &Batch, images: bool, device: &Device) -> Inputs {
        let n = b.size;
        let h = b.pad.len() / n.max(1);
        let dims = self.rotation.center.len();
        let mut js = b.joint_state.clone();
        self.joint_state.apply(&mut js);
        let mut cs = b.joint_command_history.clone();
        self.command.apply(&mut cs);
        let mut rs = b.orientation.clone();
        self.rotation.apply(&mut rs);
        let gs: Vec<i64> = b.game_state.iter().map(|&g| game_state_index(g)).collect();
        Inputs {
            joint_state: tensor3(js, [n, h, JOINT_COUNT], device),
            commands: tensor3(cs, [n, h, JOINT_COUNT], device),
            rotation: tensor3(rs, [n, h, dims], device),
            game_state: Tensor::from_data(TensorData::new(gs, [n]), device),
            frames: match images {
                true if !b.images.is_empty() => Some(frames(b, device)),
                true if !b.features.is_empty() => {
                    let k = b.image_times_ns.len() / n.max(1);
                    let dims = b.features.len() / (n * k).max(1);
                    Some(FrameInput::Features(tensor3(
                        b.features.clone(),
                        [n, k, dims],
                        device,
                    )))
                }
                _ => None,
            },
        }
    }

    /// The batch's target, normalised: `[B, F, 20]`.
    pub fn target(&self, b: &Batch, device: &Device) -> Tensor<3> {
        let mut t = b.target.clone();
        self.command.apply(&mut t);
        let f = t.len() / (b.size.max(1) * JOINT_COUNT);
        tensor3(t, [b.size, f, JOINT_COUNT], device)
    }
}

/// The embedding row of a game state.
pub fn game_state_index(g: GameState) -> i64 {
    match g {
        GameState::Playing => 0,
        GameState::Positioning => 1,
        GameState::Stopped => 2,
        GameState::Unknown => 3,
    }
}

/// Frames `[side, side, 3]` (u8, RGB) to the ImageNet-normalised CHW layout.
pub fn frame_chw(px: &[u8], out: &mut [f32]) {
    let plane = px.len() / 3;
    for (i, p) in px.chunks_exact(3).enumerate() {
        for c in 0..3 {
            out[c * plane + i] = (p[c] as f32 / 255.0 - IMAGENET_MEAN[c]) / IMAGENET_STD[c];
        }
    }
}

/// The batch's distinct frames (by recording and stamp; every padding frame is the same
/// black frame) and, per slot, which one it is: overlapping windows encode a frame once.
fn frames(b: &Batch, device: &Device) -> FrameInput {
    let slots = b.image_times_ns.len();
    let frame_len = b.images.len() / slots.max(1);
    let k = slots / b.size.max(1);
    let mut distinct: HashMap<(usize, Option<i64>), i64> = HashMap::new();
    let mut order: Vec<usize> = Vec::new();
    let index: Vec<i64> = (0..slots)
        .map(|s| {
            let key = (b.positions[s / k.max(1)].0, b.image_times_ns[s]);
            let key = match key.1 {
                Some(_) => key,
                None => (usize::MAX, None),
            };
            *distinct.entry(key).or_insert_with(|| {
                order.push(s);
                order.len() as i64 - 1
            })
        })
        .collect();
    let side = ((frame_len / 3) as f64).sqrt() as usize;
    let mut pixels = vec![0f32; order.len() * frame_len];
    pixels
        .par_chunks_mut(frame_len.max(1))
        .zip(order.par_iter())
        .for_each(|(out, &s)| frame_chw(&b.images[s * frame_len..(s + 1) * frame_len], out));
    FrameInput::Pixels {
        pixels: Tensor::from_data(
            TensorData::new(pixels, [order.len(), 3, side, side]),
            device,
        ),
        index: Tensor::from_data(TensorData::new(index, [slots]), device),
        batch: b.size,
    }
}
