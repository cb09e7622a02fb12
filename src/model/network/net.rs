//! The SoccerDiffusion network (DESIGN §8): encoders into one latent sequence, and a
//! cross-attention decoder that denoises a noisy future trajectory (its output is read as
//! the noise or as the clean trajectory, see [`Prediction`](crate::model::diffusion::schedule::Prediction)).
//!
//! `encode` and `decode` are separate because everything the encoders see is independent of
//! the diffusion step: a DDIM run encodes once and decodes N times, and distillation shares
//! the latents between teacher and student.

use burn::module::Module;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::transformer::{TransformerDecoder, TransformerDecoderConfig, TransformerEncoder};
use burn::nn::{Embedding, EmbeddingConfig, Linear, LinearConfig};
use burn::tensor::{Device, Int, Tensor};

use super::config::ModelConfig;
use super::layers::{decoder_layer, encode, encoder, keys_values, next_seed, positions};
use super::layers::{sinusoidal, with_dropout_stream};
use super::layers::{KeysValues, PatchEncoder};
use super::resnet::{ResNet18, FEATURES};
use crate::joints::JOINT_COUNT;

/// Game states the learned token distinguishes (see [`game_state_index`](super::inputs::game_state_index)).
pub const GAME_STATES: usize = 4;

/// ResNet-18 per frame, then a transformer over the frames of a window.
#[derive(Module, Debug)]
pub struct ImageEncoder {
    /// `None` with a frozen backbone: its features come stored or from the engine's
    /// [`FrozenBackbone`](super::FrozenBackbone), and it is not part of the network.
    pub backbone: Option<ResNet18>,
    /// SoccerDiffusion's head in place of the average pool: a 1x1 conv whose map is
    /// flattened (see `ModelConfig::frame_channels`).
    pub squeeze: Option<Conv2d>,
    pub proj: Linear,
    pub temporal: TransformerEncoder,
}

impl ImageEncoder {
    pub(crate) fn new(cfg: &ModelConfig, device: &Device) -> ImageEncoder {
        let trained = !cfg.frozen();
        let squeeze = cfg
            .frame_channels
            .filter(|_| trained)
            .map(|c| Conv2dConfig::new([FEATURES, c], [1, 1]).init(device));
        let temporal = ModelConfig {
            heads: cfg.image_heads(),
            ..cfg.clone()
        };
        ImageEncoder {
            backbone: trained.then(|| ResNet18::new(device)),
            squeeze,
            proj: LinearConfig::new(cfg.frame_features(), cfg.hidden).init(device),
            temporal: encoder(&temporal, cfg.image_layers, device),
        }
    }

    /// `[N, 3, S, S]` to `[N, frame features]`: the per-frame part, computed once per
    /// distinct frame.
    pub fn frame_features(&self, pixels: Tensor<4>) -> Tensor<2> {
        let backbone = self
            .backbone
            .as_ref()
            .expect("a frozen backbone's model is given stored features, never pixels");
        match &self.squeeze {
            None => backbone.forward(pixels),
            Some(conv) => {
                let map = conv.forward(backbone.feature_map(pixels));
                let [n, c, h, w] = map.dims();
                map.reshape([n, c * h * w])
            }
        }
    }

    /// `[B, K, features]` frame features to `[B, K, hidden]` tokens.
    pub fn tokens(&self, features: Tensor<3>) -> Tensor<3> {
        let x = self.proj.forward(features);
        let [_, k, h] = x.dims();
        let device = x.device();
        let x = x + positions(k, h, &device);
        encode(&self.temporal, x)
    }
}

/// The decoder's cross-attention keys and values of one batch's latents, per layer (see
/// [`SoccerDiffusion::memory`]); empty when the model has no encoders.
#[derive(Debug, Clone)]
pub struct Memory {
    layers: Vec<KeysValues>,
}

/// What a decoder pass attends to: the latents' keys and values computed once for many
/// passes, or the latents themselves.
#[derive(Clone, Copy)]
enum MemoryOf<'a> {
    Cached(&'a Memory),
    Latents(Option<&'a Tensor<3>>),
}

/// What the image encoder is given for a batch.
#[derive(Debug, Clone)]
#[allow(clippy::large_enum_variant)] // one per batch; boxing would only add a hop
pub enum FrameInput {
    /// Distinct frames `[U, 3, S, S]` and, for each of the `B * K` slots, which one it is.
    Pixels {
        pixels: Tensor<4>,
        index: Tensor<1, Int>,
        batch: usize,
    },
    /// Frame features already computed (the inference engine's cache): `[B, K, features]`.
    Features(Tensor<3>),
}

/// One batch of conditioning, normalised, on the model's device.
#[derive(Debug, Clone)]
pub struct Inputs {
    /// `[B, history, 20]`
    pub joint_state: Tensor<3>,
    /// `[B, history, 20]`
    pub commands: Tensor<3>,
    /// `[B, history, rotation dims]`
    pub rotation: Tensor<3>,
    /// `[B]`
    pub game_state: Tensor<1, Int>,
    pub frames: Option<FrameInput>,
}

impl Inputs {
    /// The windows `range` of the batch. Pixels stay whole (only the slots' index
    /// narrows): each part runs the image encoder over every frame of the batch, and its
    /// batch norms over all of them.
    pub fn narrow(&self, range: std::ops::Range<usize>) -> Inputs {
        let (start, len) = (range.start, range.len());
        let frames = self.frames.as_ref().map(|f| match f {
            FrameInput::Features(f) => FrameInput::Features(f.clone().narrow(0, start, len)),
            FrameInput::Pixels {
                pixels,
                index,
                batch,
            } => {
                let k = index.dims()[0] / (*batch).max(1);
                FrameInput::Pixels {
                    pixels: pixels.clone(),
                    index: index.clone().narrow(0, start * k, len * k),
                    batch: len,
                }
            }
        });
        Inputs {
            joint_state: self.joint_state.clone().narrow(0, start, len),
            commands: self.commands.clone().narrow(0, start, len),
            rotation: self.rotation.clone().narrow(0, start, len),
            game_state: self.game_state.clone().narrow(0, start, len),
            frames,
        }
    }

    /// Whether the frames come as pixels (the image encoder runs in the pass).
    pub fn has_pixels(&self) -> bool {
        matches!(self.frames, Some(FrameInput::Pixels { .. }))
    }
}

#[derive(Module, Debug)]
pub struct SoccerDiffusion {
    pub joints: Option<PatchEncoder>,
    pub commands: Option<PatchEncoder>,
    pub rotation: Option<PatchEncoder>,
    pub images: Option<ImageEncoder>,
    pub game_state: Option<Embedding>,
    /// Projects the sinusoidal diffusion-step embedding to its token.
    pub step: Linear,
    pub traj_in: Linear,
    pub decoder: TransformerDecoder,
    pub traj_out: Linear,
    pub hidden: usize,
}

impl SoccerDiffusion {
    pub fn new(cfg: &ModelConfig, device: &Device) -> SoccerDiffusion {
        let h = cfg.hidden;
        let rot = cfg.orientation.dims();
        SoccerDiffusion {
            joints: cfg
                .use_joints
                .then(|| PatchEncoder::new(cfg, JOINT_COUNT, cfg.joint_layers, device)),
            commands: cfg
                .use_commands
                .then(|| PatchEncoder::new(cfg, JOINT_COUNT, cfg.command_layers, device)),
            rotation: cfg
                .use_rotation
                .then(|| PatchEncoder::new(cfg, rot, cfg.rotation_layers, device)),
            images: cfg.use_images.then(|| ImageEncoder::new(cfg, device)),
            game_state: cfg
                .use_game_state
                .then(|| EmbeddingConfig::new(GAME_STATES, h).init(device)),
            step: LinearConfig::new(h, h).init(device),
            traj_in: LinearConfig::new(JOINT_COUNT, h).init(device),
            decoder: TransformerDecoderConfig::new(
                h,
                h * cfg.ff_mult,
                cfg.heads,
                cfg.decoder_layers,
            )
            .with_dropout(cfg.dropout)
            .with_norm_first(true)
            .init(device),
            traj_out: LinearConfig::new(h, JOINT_COUNT).init(device),
            hidden: h,
        }
    }

    /// Image tokens `[B, K, hidden]` from whichever form the frames come in.
    fn image_tokens(&self, enc: &ImageEncoder, frames: &FrameInput) -> Tensor<3> {
        let features = match frames {
            FrameInput::Features(f) => f.clone(),
            FrameInput::Pixels {
                pixels,
                index,
                batch,
            } => {
                let distinct = enc.frame_features(pixels.clone());
                let slots = distinct.select(0, index.clone());
                let [n, c] = slots.dims();
                slots.reshape([*batch, n / batch.max(&1), c])
            }
        };
        enc.tokens(features)
    }

    /// The latent sequence `[B, L, hidden]`; `None` when every modality is switched off.
    pub fn encode(&self, x: &Inputs) -> Option<Tensor<3>> {
        // The encoders are independent and run side by side: at inference (batch 1, 20
        // tokens) one operation is too small to keep both cores busy (the paper-size step
        // went from 95 to 69 ms on 2 cores), and in training it measured 10% faster
        // (sd-default, batch 16: 265-273 against 295-304 ms in turn). In training each
        // encoder draws its dropout masks from its own stream, seeded here in a fixed
        // order, so a seed repeats a run whatever order the threads run in.
        let seeds: [Option<u64>; 4] = std::array::from_fn(|_| {
            x.joint_state
                .is_autodiff()
                .then(|| next_seed(&x.joint_state.device()))
        });
        let run = |seed: Option<u64>, f: &(dyn Fn() -> Option<Tensor<3>> + Sync)| match seed {
            Some(s) => with_dropout_stream(s, f),
            None => f(),
        };
        let history = |e: &Option<PatchEncoder>, input: &Tensor<3>| {
            e.as_ref().map(|e| e.forward(input.clone()))
        };
        let joints = || history(&self.joints, &x.joint_state);
        let commands = || history(&self.commands, &x.commands);
        let rotation = || history(&self.rotation, &x.rotation);
        let images = || match (&self.images, &x.frames) {
            (Some(e), Some(frames)) => Some(self.image_tokens(e, frames)),
            _ => None,
        };
        // ResNet-18 over a batch's frames keeps both cores busy on its own, and beside the
        // history encoders measured slower (a training step with images 33.5 -> 40.4 s):
        // when there are pixels, the image encoder runs first, alone.
        let early = x.has_pixels().then(|| run(seeds[3], &images));
        let ((j, c), (r, i)) = rayon::join(
            || rayon::join(|| run(seeds[0], &joints), || run(seeds[1], &commands)),
            || {
                rayon::join(
                    || run(seeds[2], &rotation),
                    || early.unwrap_or_else(|| run(seeds[3], &images)),
                )
            },
        );
        let mut parts: Vec<Tensor<3>> = [j, c, r, i].into_iter().flatten().collect();
        if let Some(e) = &self.game_state {
            parts.push(e.forward(x.game_state.clone().unsqueeze_dim(1)));
        }
        (!parts.is_empty()).then(|| Tensor::cat(parts, 1))
    }

    /// The decoder's output `[B, F, 20]` for the noisy trajectory `x_t` at diffusion steps
    /// `t`, read as the noise or the clean trajectory (the model's `prediction`).
    pub fn decode(&self, latents: Option<&Tensor<3>>, x_t: Tensor<3>, t: &[usize]) -> Tensor<3> {
        match x_t.is_autodiff() {
            // A training pass decodes its latents once: the step token joins them once,
            // instead of its keys and values joining theirs in every layer.
            true => self.decoder_pass(MemoryOf::Latents(latents), x_t, t),
            false => self.decode_with(&self.memory(latents), x_t, t),
        }
    }

    /// What every decoder pass over the same latents shares: each layer's cross-attention
    /// keys and values of the latents. A DDIM run computes them once instead of per step
    /// (at patch 1 they are most of a pass: ~310 memory tokens against 10 queries).
    pub fn memory(&self, latents: Option<&Tensor<3>>) -> Memory {
        Memory {
            layers: latents.map_or_else(Vec::new, |l| {
                let kv = |layer: &burn::nn::transformer::TransformerDecoderLayer| {
                    keys_values(&layer.cross_attn, l.clone())
                };
                if l.is_autodiff() {
                    self.decoder.layers.iter().map(kv).collect()
                } else {
                    // Layer by layer side by side: one multiply of this size gains little
                    // from a second thread (PERF-NOTES), two at once keep both cores busy.
                    use rayon::prelude::*;
                    self.decoder.layers.par_iter().map(kv).collect()
                }
            }),
        }
    }

    /// `decode` from the latents' keys and values.
    pub fn decode_with(&self, memory: &Memory, x_t: Tensor<3>, t: &[usize]) -> Tensor<3> {
        self.decoder_pass(MemoryOf::Cached(memory), x_t, t)
    }

    fn decoder_pass(&self, memory: MemoryOf<'_>, x_t: Tensor<3>, t: &[usize]) -> Tensor<3> {
        let device = x_t.device();
        let [_, f, _] = x_t.dims();
        let steps: Vec<f64> = t.iter().map(|&t| t as f64).collect();
        let step = self
            .step
            .forward(sinusoidal(&steps, self.hidden, &device))
            .unsqueeze_dim(1);
        // The step is a token of the memory (as in Diffusion Policy's transformer) and is also
        // added to every trajectory token, so the noise level reaches each token directly
        // instead of only through one of ~60 attended keys.
        let mut y = self.traj_in.forward(x_t) + positions(f, self.hidden, &device) + step.clone();
        // The memory is the latents followed by the step token.
        let whole = match memory {
            MemoryOf::Latents(Some(l)) => Tensor::cat(vec![l.clone(), step.clone()], 1),
            _ => step.clone(),
        };
        for (i, layer) in self.decoder.layers.iter().enumerate() {
            let cached = match memory {
                MemoryOf::Cached(m) => m.layers.get(i),
                MemoryOf::Latents(_) => None,
            };
            y = decoder_layer(layer, y, cached, whole.clone());
        }
        // No final layer norm: it normalises away the magnitude of the trajectory tokens,
        // which the head has to reproduce. On the two-mode task (400 steps, epsilon
        // prediction) dropping it took the samples landing between the modes from 48 of 64
        // to 13 of 64.
        self.traj_out.forward(y)
    }

    /// Encode and decode in one pass (training).
    pub fn forward(&self, x: &Inputs, x_t: Tensor<3>, t: &[usize]) -> Tensor<3> {
        let latents = self.encode(x);
        self.decode(latents.as_ref(), x_t, t)
    }
}
