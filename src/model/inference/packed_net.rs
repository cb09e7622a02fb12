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
use std::sync::OnceLock;

use crate::model::kernels::host::host;
use crate::model::kernels::layer_norm::NORM_EPSILON;
use crate::model::kernels::packed::{Activation::Gelu, PackedLinear, SharedOut};
use crate::model::kernels::team::Team;
use crate::model::kernels::vector_math::dot;
use crate::model::network::layers::{sinusoidal_table, PatchEncoder};
use crate::model::network::net::SoccerDiffusion;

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

/// Rows of `d`-wide blocks inside a wider matrix: row `i` starts at `data[i * ld]` (the
/// keys and values inside a layer's side-by-side outputs).
#[derive(Clone, Copy)]
struct Rows<'a> {
    data: &'a [f32],
    ld: usize,
    rows: usize,
}

impl<'a> Rows<'a> {
    /// Columns `from..` of `x`'s rows of `ld`.
    fn of(x: &'a [f32], ld: usize, from: usize) -> Rows<'a> {
        Rows {
            data: &x[from.min(x.len())..],
            ld,
            rows: x.len() / ld,
        }
    }

    fn row(&self, i: usize, cols: std::ops::Range<usize>) -> &'a [f32] {
        &self.data[i * self.ld..][cols]
    }
}

/// Keys and values of some tokens side by side, `[tokens, 2d]` (one product makes both).
type KeysValues = Vec<f32>;

/// One attention to compute: `q`'s rows (`d` wide) against the keys and values of
/// `memory`'s parts in turn (the cached part, then the new one, without copying them
/// together).
struct Attend<'a> {
    q: Rows<'a>,
    memory: Vec<(Rows<'a>, Rows<'a>)>,
    d: usize,
    heads: usize,
}

/// Keys and values rows of a `[tokens, 2d]` block.
fn keys_values(kv: &[f32], d: usize) -> (Rows<'_>, Rows<'_>) {
    (Rows::of(kv, 2 * d, 0), Rows::of(kv, 2 * d, d))
}

/// Self-attention, its queries, keys and values made by one product.
struct SelfAttention {
    qkv: PackedLinear,
    output: PackedLinear,
    heads: usize,
}

impl SelfAttention {
    fn new(m: &MultiHeadAttention) -> SelfAttention {
        SelfAttention {
            qkv: PackedLinear::side_by_side(&[&m.query, &m.key, &m.value]),
            output: PackedLinear::from_linear(&m.output),
            heads: m.n_heads,
        }
    }

    /// The attention of `qkv`'s rows (this layer's `[n, 3d]` products) to themselves.
    fn attend<'a>(&self, qkv: &'a [f32]) -> Attend<'a> {
        let d = self.output.outputs();
        Attend {
            q: Rows::of(qkv, 3 * d, 0),
            memory: vec![(Rows::of(qkv, 3 * d, d), Rows::of(qkv, 3 * d, 2 * d))],
            d,
            heads: self.heads,
        }
    }
}

/// Cross-attention: queries from the layer's rows, keys and values from the memory's.
struct CrossAttention {
    query: PackedLinear,
    kv: PackedLinear,
    output: PackedLinear,
    heads: usize,
}

impl CrossAttention {
    fn new(m: &MultiHeadAttention) -> CrossAttention {
        CrossAttention {
            query: PackedLinear::from_linear(&m.query),
            kv: PackedLinear::side_by_side(&[&m.key, &m.value]),
            output: PackedLinear::from_linear(&m.output),
            heads: m.n_heads,
        }
    }
}

/// Scaled dot-product attention of every job, each (job, head) one part of a single team
/// call: each job's context `[n, d]`, head `h` in columns `h * d / heads..`.
fn attend_all(jobs: &[Attend]) -> Vec<Vec<f32>> {
    let mut outs: Vec<Vec<f32>> = jobs.iter().map(|j| vec![0.0; j.q.rows * j.d]).collect();
    let shared: Vec<SharedOut> = outs.iter_mut().map(|o| SharedOut::new(o)).collect();
    let mut firsts = Vec::with_capacity(jobs.len());
    let mut parts = 0;
    for j in jobs {
        firsts.push(parts);
        parts += j.heads;
    }
    Team::get().for_each(parts, &|part| {
        let i = firsts.partition_point(|&f| f <= part) - 1;
        head_attention(&jobs[i], part - firsts[i], &shared[i]);
    });
    outs
}

/// Head `h` of `job` into its columns of `context` (`[n, d]`), touching no others: the
/// heads of one context run side by side.
fn head_attention(job: &Attend, h: usize, context: &SharedOut) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU has AVX-512F (checked above).
            return unsafe { head_attention_avx512(job, h, context) };
        }
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            // SAFETY: the CPU has AVX2 and FMA (checked above).
            return unsafe { head_attention_avx2(job, h, context) };
        }
    }
    head_attention_body(job, h, context)
}

/// The same loops compiled for AVX2 and FMA (8 lanes a register).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn head_attention_avx2(job: &Attend, h: usize, context: &SharedOut) {
    head_attention_body(job, h, context)
}

/// The same loops compiled for AVX-512 (16 lanes a register).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn head_attention_avx512(job: &Attend, h: usize, context: &SharedOut) {
    head_attention_body(job, h, context)
}

#[inline(always)]
fn head_attention_body(job: &Attend, h: usize, context: &SharedOut) {
    let (d, dk) = (job.d, job.d / job.heads);
    let keys: usize = job.memory.iter().map(|(k, _)| k.rows).sum();
    let scale = 1.0 / (dk as f32).sqrt();
    let cols = h * dk..(h + 1) * dk;
    let mut scores = vec![0.0; keys];
    for i in 0..job.q.rows {
        let qi = job.q.row(i, cols.clone());
        let rows = job
            .memory
            .iter()
            .flat_map(|(k, _)| (0..k.rows).map(|j| k.row(j, cols.clone())));
        for (s, kj) in scores.iter_mut().zip(rows) {
            *s = dot(qi, kj) * scale;
        }
        let max = scores.iter().fold(f32::NEG_INFINITY, |m, s| m.max(*s));
        let mut sum = 0.0;
        scores.iter_mut().for_each(|s| {
            *s = (*s - max).exp();
            sum += *s;
        });
        // SAFETY: head h's columns of row i, which no other head writes.
        let out = unsafe { context.range(i * d + cols.start, dk) };
        let rows = job
            .memory
            .iter()
            .flat_map(|(_, v)| (0..v.rows).map(|j| v.row(j, cols.clone())));
        for (s, vj) in scores.iter().zip(rows) {
            let w = s / sum;
            out.iter_mut().zip(vj).for_each(|(o, x)| *o += w * x);
        }
    }
}

/// The position-wise feed-forward: GELU applied as the inner product stores its outputs.
struct FeedForward {
    inner: PackedLinear,
    outer: PackedLinear,
}

impl FeedForward {
    fn new(ff: &PositionWiseFeedForward) -> FeedForward {
        let approximate = matches!(&ff.activation, Activation::Gelu(g) if g.approximate);
        FeedForward {
            inner: PackedLinear::from_linear(&ff.linear_inner).then(Gelu { approximate }),
            outer: PackedLinear::from_linear(&ff.linear_outer),
        }
    }
}

fn add(x: &mut [f32], y: &[f32]) {
    x.iter_mut().zip(y).for_each(|(a, b)| *a += b);
}

/// A pre-norm residual branch for several rows at once: each `xs[i]` plus
/// `layers[i](inner(norms[i](xs[i])))`, where `inner` takes every normed input together
/// (attention, or a feed-forward's first product) and the `layers` run in one team call.
fn residual_many(
    xs: &mut [&mut Vec<f32>],
    norms: &[&Norm],
    layers: &[&PackedLinear],
    inner: impl Fn(&[Vec<f32>]) -> Vec<Vec<f32>>,
) {
    let h: Vec<Vec<f32>> = xs.iter().zip(norms).map(|(x, n)| n.forward(x)).collect();
    let mid = inner(&h);
    let jobs: Vec<(&PackedLinear, &[f32])> =
        layers.iter().zip(&mid).map(|(l, m)| (*l, &m[..])).collect();
    for (x, y) in xs.iter_mut().zip(PackedLinear::forward_many(&jobs)) {
        add(x, &y);
    }
}

/// A pre-norm encoder layer (see `layers::encode`).
struct EncoderLayer {
    norm_attention: Norm,
    attention: SelfAttention,
    norm_ff: Norm,
    ff: FeedForward,
}

impl EncoderLayer {
    fn new(l: &TransformerEncoderLayer) -> EncoderLayer {
        EncoderLayer {
            norm_attention: Norm::new(&l.norm_2),
            attention: SelfAttention::new(&l.mha),
            norm_ff: Norm::new(&l.norm_1),
            ff: FeedForward::new(&l.pwff),
        }
    }

    /// Each layer on its own rows, side by side: each of a layer's steps (the products,
    /// the attention) one team call for all of them.
    fn forward_together(layers: &[&EncoderLayer], xs: &mut [&mut Vec<f32>]) {
        let norms: Vec<&Norm> = layers.iter().map(|l| &l.norm_attention).collect();
        let outputs: Vec<&PackedLinear> = layers.iter().map(|l| &l.attention.output).collect();
        residual_many(xs, &norms, &outputs, |h| {
            let jobs: Vec<(&PackedLinear, &[f32])> = layers
                .iter()
                .zip(h)
                .map(|(l, h)| (&l.attention.qkv, &h[..]))
                .collect();
            let qkv = PackedLinear::forward_many(&jobs);
            let attend: Vec<Attend> = layers
                .iter()
                .zip(&qkv)
                .map(|(l, t)| l.attention.attend(t))
                .collect();
            attend_all(&attend)
        });
        let norms: Vec<&Norm> = layers.iter().map(|l| &l.norm_ff).collect();
        let outers: Vec<&PackedLinear> = layers.iter().map(|l| &l.ff.outer).collect();
        residual_many(xs, &norms, &outers, |h| {
            let jobs: Vec<(&PackedLinear, &[f32])> = layers
                .iter()
                .zip(h)
                .map(|(l, h)| (&l.ff.inner, &h[..]))
                .collect();
            PackedLinear::forward_many(&jobs)
        });
    }
}

fn encoder_layers(e: &TransformerEncoder) -> Vec<EncoderLayer> {
    e.layers.iter().map(EncoderLayer::new).collect()
}

/// A pre-norm decoder layer (see `layers::decoder_layer`).
struct DecoderLayer {
    norm_self: Norm,
    self_attention: SelfAttention,
    norm_cross: Norm,
    cross_attention: CrossAttention,
    norm_ff: Norm,
    ff: FeedForward,
}

impl DecoderLayer {
    fn new(l: &TransformerDecoderLayer) -> DecoderLayer {
        DecoderLayer {
            norm_self: Norm::new(&l.norm_3),
            self_attention: SelfAttention::new(&l.self_attn),
            norm_cross: Norm::new(&l.norm_1),
            cross_attention: CrossAttention::new(&l.cross_attn),
            norm_ff: Norm::new(&l.norm_2),
            ff: FeedForward::new(&l.pwff),
        }
    }

    /// Attending to the memory's `cached` keys and values (if any) and then `tail`'s.
    fn forward(&self, x: &mut Vec<f32>, cached: Option<&KeysValues>, tail: &KeysValues) {
        let mut xs = [x];
        let a = &self.self_attention;
        residual_many(&mut xs, &[&self.norm_self], &[&a.output], |h| {
            let qkv = a.qkv.forward(&h[0]);
            attend_all(&[a.attend(&qkv)])
        });
        let c = &self.cross_attention;
        residual_many(&mut xs, &[&self.norm_cross], &[&c.output], |h| {
            let q = c.query.forward(&h[0]);
            let d = c.output.outputs();
            let memory = cached.into_iter().chain([tail]);
            attend_all(&[Attend {
                q: Rows::of(&q, d, 0),
                memory: memory.map(|kv| keys_values(kv, d)).collect(),
                d,
                heads: c.heads,
            }])
        });
        residual_many(&mut xs, &[&self.norm_ff], &[&self.ff.outer], |h| {
            vec![self.ff.inner.forward(&h[0])]
        });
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
        // Each history's rows, read as `[T / patch, patch * dims]` (the same memory), and
        // the frames' features: embedded, then through their encoders side by side, layer
        // by layer (as `SoccerDiffusion::encode` runs them side by side).
        let mut streams: Vec<(&PackedLinear, &[f32], &Positions, &[EncoderLayer])> = [
            (&self.joints, &x.joint_state),
            (&self.commands, &x.commands),
            (&self.rotation, &x.rotation),
        ]
        .into_iter()
        .filter_map(|(e, input)| {
            e.as_ref()
                .map(|e| (&e.embed, &input[..], &e.positions, &e.layers[..]))
        })
        .collect();
        if let (Some(e), Some(f)) = (&self.images, &x.frames) {
            streams.push((&e.proj, f, &e.positions, &e.layers));
        }
        let jobs: Vec<(&PackedLinear, &[f32])> = streams.iter().map(|s| (s.0, s.1)).collect();
        let mut ys: Vec<Vec<f32>> = PackedLinear::forward_many(&jobs)
            .into_iter()
            .zip(&streams)
            .map(|(y, s)| s.2.add(y, s.0.outputs()))
            .collect();
        let depth = streams.iter().map(|s| s.3.len()).max().unwrap_or(0);
        for i in 0..depth {
            let (layers, mut xs): (Vec<&EncoderLayer>, Vec<&mut Vec<f32>>) = streams
                .iter()
                .zip(ys.iter_mut())
                .filter_map(|(s, y)| s.3.get(i).map(|l| (l, y)))
                .unzip();
            EncoderLayer::forward_together(&layers, &mut xs);
        }
        let mut latents = ys.concat();
        if let Some(table) = &self.game_state {
            let h = self.hidden;
            latents.extend_from_slice(&table[x.game_state * h..(x.game_state + 1) * h]);
        }
        (!latents.is_empty()).then_some(latents)
    }

    /// What every decoder pass over the same latents shares (see `SoccerDiffusion::memory`):
    /// every layer's cross-attention keys and values, in one team call.
    pub fn memory(&self, latents: Option<&[f32]>) -> PackedMemory {
        let layers = latents.map_or_else(Vec::new, |l| {
            let jobs: Vec<(&PackedLinear, &[f32])> = self
                .decoder
                .iter()
                .map(|layer| (&layer.cross_attention.kv, l))
                .collect();
            PackedLinear::forward_many(&jobs)
        });
        PackedMemory { layers }
    }

    /// The decoder's output `[F, 20]` for the noisy trajectory `x_t` `[F, 20]` at step `t`.
    pub fn decode_with(&self, memory: &PackedMemory, x_t: &[f32], t: usize) -> Vec<f32> {
        let h = self.hidden;
        let step = self.step.forward(&sinusoidal_table(&[t as f64], h));
        let mut y = self.trajectory_positions.add(self.traj_in.forward(x_t), h);
        y.chunks_exact_mut(h).for_each(|row| add(row, &step));
        // The step token's keys and values in every layer, all at once: they do not
        // depend on the layers before.
        let jobs: Vec<(&PackedLinear, &[f32])> = self
            .decoder
            .iter()
            .map(|l| (&l.cross_attention.kv, &step[..]))
            .collect();
        let tails = PackedLinear::forward_many(&jobs);
        for (i, (layer, tail)) in self.decoder.iter().zip(&tails).enumerate() {
            layer.forward(&mut y, memory.layers.get(i), tail);
        }
        self.traj_out.forward(&y)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::joints::JOINT_COUNT;
    use crate::model::network::config::Config;
    use crate::model::network::net::{FrameInput, Inputs};
    use crate::model::network::synthetic::Jitter;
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
