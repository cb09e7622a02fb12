//! The network for one window at a time, on the host, with every linear layer packed once
//! ([`PackedLinear`]): the inference engine's forward pass.
//!
//! The same function as [`SoccerDiffusion::encode`], [`SoccerDiffusion::memory`] and
//! [`SoccerDiffusion::decode_with`] at batch one (a test holds them equal on every preset),
//! for the layers `SoccerDiffusion::new` builds: pre-norm transformer layers with GELU
//! feed-forwards and burn's layer norms. At this size a burn operation costs more in
//! dispatch and allocation than in arithmetic, and its multiplies repack their weights on
//! every call; here each layer is a few loops over rows of at most a few hundred values.

use burn::nn::activation::Activation;
use burn::nn::attention::MultiHeadAttention;
use burn::nn::transformer::{
    PositionWiseFeedForward, TransformerDecoderLayer, TransformerEncoder, TransformerEncoderLayer,
};
use burn::nn::LayerNorm;
use rayon::prelude::*;
use std::sync::OnceLock;

use super::inputs::host;
use super::layers::{sinusoidal_table, PatchEncoder};
use super::net::SoccerDiffusion;
use super::on_workers;
use super::packed::PackedLinear;

/// One window's conditioning on the host, normalised as the network takes it.
#[derive(Debug, Clone, PartialEq)]
pub struct OneWindow {
    /// `[history, 20]`
    pub joint_state: Vec<f32>,
    /// `[history, 20]`
    pub commands: Vec<f32>,
    /// `[history, rotation dims]`
    pub rotation: Vec<f32>,
    /// The game-state token's index.
    pub game_state: usize,
    /// `[image history, frame features]`, when the model sees images.
    pub frames: Option<Vec<f32>>,
}

/// The epsilon of burn's `LayerNormConfig` default, which every transformer layer uses.
const NORM_EPSILON: f32 = 1e-5;

struct Norm {
    gamma: Vec<f32>,
    beta: Vec<f32>,
}

impl Norm {
    fn new(n: &LayerNorm) -> Norm {
        let gamma = host(n.gamma.val());
        let beta = n
            .beta
            .as_ref()
            .map_or_else(|| vec![0.0; gamma.len()], |b| host(b.val()));
        Norm { gamma, beta }
    }

    /// Each row of `x` normalised (biased variance, as burn's).
    fn forward(&self, x: &[f32]) -> Vec<f32> {
        let d = self.gamma.len();
        let mut y = x.to_vec();
        for row in y.chunks_exact_mut(d) {
            let mean = row.iter().sum::<f32>() / d as f32;
            let var = row.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / d as f32;
            let inv = 1.0 / (var + NORM_EPSILON).sqrt();
            for ((v, g), b) in row.iter_mut().zip(&self.gamma).zip(&self.beta) {
                *v = (*v - mean) * inv * g + b;
            }
        }
        y
    }
}

struct Attention {
    query: PackedLinear,
    key: PackedLinear,
    value: PackedLinear,
    output: PackedLinear,
    heads: usize,
}

/// One attention's keys and values `[tokens, d]`.
type KeysValues = (Vec<f32>, Vec<f32>);

impl Attention {
    fn new(m: &MultiHeadAttention) -> Attention {
        Attention {
            query: PackedLinear::from_linear(&m.query),
            key: PackedLinear::from_linear(&m.key),
            value: PackedLinear::from_linear(&m.value),
            output: PackedLinear::from_linear(&m.output),
            heads: m.n_heads,
        }
    }

    fn keys_values(&self, memory: &[f32]) -> KeysValues {
        (self.key.forward(memory), self.value.forward(memory))
    }

    /// Attention of `query` rows to the keys and values of `memory`'s parts, in turn.
    fn forward(&self, query: &[f32], memory: &[&KeysValues]) -> Vec<f32> {
        let d = self.query.outputs();
        let q = self.query.forward(query);
        let memory: Vec<(&[f32], &[f32])> = memory.iter().map(|(k, v)| (&k[..], &v[..])).collect();
        let context = heads_attention(&q, &memory, d, self.heads);
        self.output.forward(&context)
    }

    /// Self-attention of `x`'s rows.
    fn itself(&self, x: &[f32]) -> Vec<f32> {
        self.forward(x, &[&self.keys_values(x)])
    }
}

/// Scaled dot-product attention of every head: `q` `[n, d]` against the keys and values of
/// `memory`'s parts in turn (each `[keys, d]`: the cached part, then the new one, without
/// copying them together); head `h` in columns `h * d / heads..`; the context `[n, d]`.
fn heads_attention(q: &[f32], memory: &[(&[f32], &[f32])], d: usize, heads: usize) -> Vec<f32> {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU has AVX-512F (checked above).
            return unsafe { heads_attention_avx512(q, memory, d, heads) };
        }
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            // SAFETY: the CPU has AVX2 and FMA (checked above).
            return unsafe { heads_attention_avx2(q, memory, d, heads) };
        }
    }
    heads_attention_body(q, memory, d, heads)
}

/// The same loops compiled for AVX2 and FMA (8 lanes a register).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn heads_attention_avx2(
    q: &[f32],
    memory: &[(&[f32], &[f32])],
    d: usize,
    heads: usize,
) -> Vec<f32> {
    heads_attention_body(q, memory, d, heads)
}

/// The same loops compiled for AVX-512 (16 lanes a register).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn heads_attention_avx512(
    q: &[f32],
    memory: &[(&[f32], &[f32])],
    d: usize,
    heads: usize,
) -> Vec<f32> {
    heads_attention_body(q, memory, d, heads)
}

#[inline(always)]
fn heads_attention_body(
    q: &[f32],
    memory: &[(&[f32], &[f32])],
    d: usize,
    heads: usize,
) -> Vec<f32> {
    let (n, dk) = (q.len() / d, d / heads);
    let keys: usize = memory.iter().map(|(k, _)| k.len() / d).sum();
    let scale = 1.0 / (dk as f32).sqrt();
    let mut context = vec![0.0; n * d];
    let mut scores = vec![0.0; keys];
    for h in 0..heads {
        let cols = h * dk..(h + 1) * dk;
        for i in 0..n {
            let qi = &q[i * d..][cols.clone()];
            let rows = memory.iter().flat_map(|(k, _)| k.chunks_exact(d));
            for (s, kj) in scores.iter_mut().zip(rows) {
                *s = dot(qi, &kj[cols.clone()]) * scale;
            }
            let max = scores.iter().fold(f32::NEG_INFINITY, |m, s| m.max(*s));
            let mut sum = 0.0;
            scores.iter_mut().for_each(|s| {
                *s = (*s - max).exp();
                sum += *s;
            });
            let out = &mut context[i * d..][cols.clone()];
            let rows = memory.iter().flat_map(|(_, v)| v.chunks_exact(d));
            for (s, vj) in scores.iter().zip(rows) {
                let w = s / sum;
                out.iter_mut()
                    .zip(&vj[cols.clone()])
                    .for_each(|(o, x)| *o += w * x);
            }
        }
    }
    context
}

/// A dot product in 16 independent lanes (a sum in one would be one long dependency chain,
/// which the compiler may not reorder).
#[inline(always)]
fn dot(a: &[f32], b: &[f32]) -> f32 {
    let mut lanes = [0f32; 16];
    let (ca, cb) = (a.chunks_exact(16), b.chunks_exact(16));
    let tail: f32 = ca
        .remainder()
        .iter()
        .zip(cb.remainder())
        .map(|(x, y)| x * y)
        .sum();
    for (x, y) in ca.zip(cb) {
        for l in 0..16 {
            lanes[l] += x[l] * y[l];
        }
    }
    lanes.iter().sum::<f32>() + tail
}

struct FeedForward {
    inner: PackedLinear,
    outer: PackedLinear,
    /// Tanh-approximated GELU instead of the exact one.
    approximate: bool,
}

impl FeedForward {
    fn new(ff: &PositionWiseFeedForward) -> FeedForward {
        FeedForward {
            inner: PackedLinear::from_linear(&ff.linear_inner),
            outer: PackedLinear::from_linear(&ff.linear_outer),
            approximate: matches!(&ff.activation, Activation::Gelu(g) if g.approximate),
        }
    }

    fn forward(&self, x: &[f32]) -> Vec<f32> {
        let mut h = self.inner.forward(x);
        for v in &mut h {
            *v = if self.approximate {
                let c = (2.0 / std::f32::consts::PI).sqrt();
                0.5 * *v * (1.0 + (c * (*v + 0.044715 * *v * *v * *v)).tanh())
            } else {
                0.5 * *v * (1.0 + libm::erff(*v * std::f32::consts::FRAC_1_SQRT_2))
            };
        }
        self.outer.forward(&h)
    }
}

fn add(x: &mut [f32], y: &[f32]) {
    x.iter_mut().zip(y).for_each(|(a, b)| *a += b);
}

/// A pre-norm encoder layer (see `layers::encode`).
struct EncoderLayer {
    norm_attention: Norm,
    attention: Attention,
    norm_ff: Norm,
    ff: FeedForward,
}

impl EncoderLayer {
    fn new(l: &TransformerEncoderLayer) -> EncoderLayer {
        EncoderLayer {
            norm_attention: Norm::new(&l.norm_2),
            attention: Attention::new(&l.mha),
            norm_ff: Norm::new(&l.norm_1),
            ff: FeedForward::new(&l.pwff),
        }
    }

    fn forward(&self, x: &mut [f32]) {
        let h = self.norm_attention.forward(x);
        add(x, &self.attention.itself(&h));
        add(x, &self.ff.forward(&self.norm_ff.forward(x)));
    }
}

fn encoder_layers(e: &TransformerEncoder) -> Vec<EncoderLayer> {
    e.layers.iter().map(EncoderLayer::new).collect()
}

/// A pre-norm decoder layer (see `layers::decoder_layer`).
struct DecoderLayer {
    norm_self: Norm,
    self_attention: Attention,
    norm_cross: Norm,
    cross_attention: Attention,
    norm_ff: Norm,
    ff: FeedForward,
}

impl DecoderLayer {
    fn new(l: &TransformerDecoderLayer) -> DecoderLayer {
        DecoderLayer {
            norm_self: Norm::new(&l.norm_3),
            self_attention: Attention::new(&l.self_attn),
            norm_cross: Norm::new(&l.norm_1),
            cross_attention: Attention::new(&l.cross_attn),
            norm_ff: Norm::new(&l.norm_2),
            ff: FeedForward::new(&l.pwff),
        }
    }

    /// Attending to the memory's `cached` keys and values (if any) and then `tail`'s.
    fn forward(&self, x: &mut [f32], cached: Option<&KeysValues>, tail: &KeysValues) {
        let h = self.norm_self.forward(x);
        add(x, &self.self_attention.itself(&h));
        let h = self.norm_cross.forward(x);
        let memory: Vec<&KeysValues> = cached.into_iter().chain([tail]).collect();
        add(x, &self.cross_attention.forward(&h, &memory));
        add(x, &self.ff.forward(&self.norm_ff.forward(x)));
    }
}

/// The sinusoidal positions added to one place's rows, computed on first use: each place
/// sees the same number of rows every call, and the table (a sine or cosine per value)
/// would otherwise be recomputed on every step.
#[derive(Default)]
struct Positions(OnceLock<Vec<f32>>);

impl Positions {
    /// `x` (rows of `d`) plus the positions of its rows.
    fn add(&self, mut x: Vec<f32>, d: usize) -> Vec<f32> {
        let table = |rows: usize| {
            let positions: Vec<f64> = (0..rows).map(|i| i as f64).collect();
            sinusoidal_table(&positions, d)
        };
        let rows = x.len() / d;
        let cached = self.0.get_or_init(|| table(rows));
        if cached.len() == x.len() {
            add(&mut x, cached);
        } else {
            add(&mut x, &table(rows));
        }
        x
    }
}

/// A history's patch embedding and encoder (see `PatchEncoder::forward`).
struct History {
    embed: PackedLinear,
    positions: Positions,
    layers: Vec<EncoderLayer>,
}

impl History {
    fn new(p: &PatchEncoder) -> History {
        History {
            embed: PackedLinear::from_linear(&p.embed),
            positions: Positions::default(),
            layers: encoder_layers(&p.encoder),
        }
    }

    /// `[T, dims]` rows, read as `[T / patch, patch * dims]` (the same memory).
    fn forward(&self, x: &[f32]) -> Vec<f32> {
        let mut y = self
            .positions
            .add(self.embed.forward(x), self.embed.outputs());
        self.layers.iter().for_each(|l| l.forward(&mut y));
        y
    }
}

/// The image encoder's per-window part (see `ImageEncoder::tokens`).
struct Images {
    proj: PackedLinear,
    positions: Positions,
    layers: Vec<EncoderLayer>,
}

/// The network of a [`SoccerDiffusion`] for one window, its weights as they were given.
pub struct PackedNet {
    joints: Option<History>,
    commands: Option<History>,
    rotation: Option<History>,
    images: Option<Images>,
    /// The game-state embedding `[states, hidden]`.
    game_state: Option<Vec<f32>>,
    step: PackedLinear,
    traj_in: PackedLinear,
    trajectory_positions: Positions,
    decoder: Vec<DecoderLayer>,
    traj_out: PackedLinear,
    hidden: usize,
}

/// Every decoder layer's cross-attention keys and values of one window's latents.
pub struct PackedMemory {
    layers: Vec<KeysValues>,
}

impl PackedNet {
    pub fn new(net: &SoccerDiffusion) -> PackedNet {
        let history = |p: &Option<PatchEncoder>| p.as_ref().map(History::new);
        PackedNet {
            joints: history(&net.joints),
            commands: history(&net.commands),
            rotation: history(&net.rotation),
            images: net.images.as_ref().map(|e| Images {
                proj: PackedLinear::from_linear(&e.proj),
                positions: Positions::default(),
                layers: encoder_layers(&e.temporal),
            }),
            game_state: net.game_state.as_ref().map(|e| host(e.weight.val())),
            step: PackedLinear::from_linear(&net.step),
            traj_in: PackedLinear::from_linear(&net.traj_in),
            trajectory_positions: Positions::default(),
            decoder: net.decoder.layers.iter().map(DecoderLayer::new).collect(),
            traj_out: PackedLinear::from_linear(&net.traj_out),
            hidden: net.hidden,
        }
    }

    /// The latent sequence `[L, hidden]`; `None` when every modality is switched off.
    pub fn encode(&self, x: &OneWindow) -> Option<Vec<f32>> {
        on_workers(|| self.encode_here(x))
    }

    fn encode_here(&self, x: &OneWindow) -> Option<Vec<f32>> {
        let history = |e: &Option<History>, input: &[f32]| e.as_ref().map(|e| e.forward(input));
        let images = || match (&self.images, &x.frames) {
            (Some(e), Some(f)) => {
                let mut y = e.positions.add(e.proj.forward(f), self.hidden);
                e.layers.iter().for_each(|l| l.forward(&mut y));
                Some(y)
            }
            _ => None,
        };
        // Side by side, as `SoccerDiffusion::encode`.
        let ((j, c), (r, i)) = rayon::join(
            || {
                rayon::join(
                    || history(&self.joints, &x.joint_state),
                    || history(&self.commands, &x.commands),
                )
            },
            || rayon::join(|| history(&self.rotation, &x.rotation), images),
        );
        let mut latents: Vec<f32> = [j, c, r, i].into_iter().flatten().flatten().collect();
        if let Some(table) = &self.game_state {
            let h = self.hidden;
            latents.extend_from_slice(&table[x.game_state * h..(x.game_state + 1) * h]);
        }
        (!latents.is_empty()).then_some(latents)
    }

    /// What every decoder pass over the same latents shares (see `SoccerDiffusion::memory`).
    pub fn memory(&self, latents: Option<&[f32]>) -> PackedMemory {
        let layers = on_workers(|| {
            latents.map_or_else(Vec::new, |l| {
                self.decoder
                    .par_iter()
                    .map(|layer| layer.cross_attention.keys_values(l))
                    .collect()
            })
        });
        PackedMemory { layers }
    }

    /// The decoder's output `[F, 20]` for the noisy trajectory `x_t` `[F, 20]` at step `t`.
    pub fn decode_with(&self, memory: &PackedMemory, x_t: &[f32], t: usize) -> Vec<f32> {
        on_workers(|| {
            let h = self.hidden;
            let step = self.step.forward(&sinusoidal_table(&[t as f64], h));
            let mut y = self.trajectory_positions.add(self.traj_in.forward(x_t), h);
            y.chunks_exact_mut(h).for_each(|row| add(row, &step));
            // The step token's keys and values in every layer, all at once: they do not
            // depend on the layers before, and one row is too little work to share out.
            let tails: Vec<KeysValues> = self
                .decoder
                .par_iter()
                .map(|l| l.cross_attention.keys_values(&step))
                .collect();
            for (i, (layer, tail)) in self.decoder.iter().zip(&tails).enumerate() {
                layer.forward(&mut y, memory.layers.get(i), tail);
            }
            self.traj_out.forward(&y)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::joints::JOINT_COUNT;
    use crate::model::config::Config;
    use crate::model::net::{FrameInput, Inputs};
    use crate::model::synthetic::Jitter;
    use burn::module::Module;
    use burn::tensor::{Distribution, Int, Tensor, TensorData};

    fn close(ours: &[f32], theirs: &[f32], what: &str) {
        assert_eq!(ours.len(), theirs.len(), "{what}");
        let scale = theirs.iter().fold(0f32, |m, v| m.max(v.abs()));
        let diff = ours
            .iter()
            .zip(theirs)
            .fold(0f32, |m, (a, b)| m.max((a - b).abs()));
        assert!(
            scale > 0.0 && diff <= 1e-4 * scale,
            "{what}: {diff} of {scale}"
        );
    }

    /// On every preset (with images where the preset has them, and without), the packed
    /// network's latents, memory and decoder output are the burn network's.
    #[test]
    fn packed_network_is_the_burn_network() {
        let device = crate::model::cpu();
        let rand = |n: usize| {
            host(Tensor::<1>::random(
                [n],
                Distribution::Normal(0.0, 1.0),
                &device,
            ))
        };
        for name in Config::PRESETS {
            device.seed(13);
            let m = Config::preset(name).expect("preset").model;
            let net = SoccerDiffusion::new(&m, &device).map(&mut Jitter);
            let packed = PackedNet::new(&net);
            let (h, dims) = (m.history, m.orientation.dims());
            let window = OneWindow {
                joint_state: rand(h * JOINT_COUNT),
                commands: rand(h * JOINT_COUNT),
                rotation: rand(h * dims),
                game_state: 2,
                frames: m
                    .use_images
                    .then(|| rand(m.image_history * m.frame_features())),
            };
            let t3 = |v: &[f32], shape: [usize; 3]| {
                Tensor::<3>::from_data(TensorData::new(v.to_vec(), shape), &device)
            };
            let inputs = Inputs {
                joint_state: t3(&window.joint_state, [1, h, JOINT_COUNT]),
                commands: t3(&window.commands, [1, h, JOINT_COUNT]),
                rotation: t3(&window.rotation, [1, h, dims]),
                game_state: Tensor::<1, Int>::from_data(TensorData::new(vec![2i64], [1]), &device),
                frames: window
                    .frames
                    .as_ref()
                    .map(|f| FrameInput::Features(t3(f, [1, m.image_history, m.frame_features()]))),
            };
            let theirs = net.encode(&inputs).expect("latents");
            let ours = packed.encode(&window).expect("latents");
            close(&ours, &host(theirs.clone()), &format!("{name} latents"));
            let x_t = rand(m.target * JOINT_COUNT);
            let t = m.diffusion_steps / 3;
            let burn_memory = net.memory(Some(&theirs));
            let memory = packed.memory(Some(&ours));
            let theirs = net.decode_with(&burn_memory, t3(&x_t, [1, m.target, JOINT_COUNT]), &[t]);
            let ours = packed.decode_with(&memory, &x_t, t);
            close(&ours, &host(theirs), &format!("{name} decoder"));
        }
    }
}
