//! Building blocks shared by the encoders and the decoder: sinusoidal embeddings, the
//! patch-embedding transformer encoder used for every 50 Hz history, and the forward pass
//! of burn's pre-norm transformer layers (their modules hold the weights), written out so
//! the decoder can reuse the latents' keys and values and dropout draws its masks fast.

use burn::module::Module;
use burn::nn::activation::Activation;
use burn::nn::attention::MultiHeadAttention;
use burn::nn::transformer::{
    PositionWiseFeedForward, TransformerDecoderLayer, TransformerEncoder, TransformerEncoderConfig,
};
use burn::nn::{Dropout, Linear, LinearConfig};
use burn::tensor::{Device, Distribution, Tensor, TensorData};

use super::config::ModelConfig;
use crate::model::kernels::attention::attention_heads;
use crate::model::kernels::dropout::{dropout_masked, Dropping};
use crate::model::kernels::gelu::gelu;
use crate::model::kernels::layer_norm::layer_norm;
use crate::model::kernels::linear::linear_rows;
use crate::rng::SplitMix;

/// `[len, dim]` sinusoidal table of `positions` (Vaswani et al.): sin on the first half of
/// the features, cos on the second, frequencies from 1 down to 1/10000.
pub fn sinusoidal(positions: &[f64], dim: usize, device: &Device) -> Tensor<2> {
    let out = sinusoidal_table(positions, dim);
    Tensor::from_data(TensorData::new(out, [positions.len(), dim]), device)
}

/// `sinusoidal`'s table on the host, row-major.
pub fn sinusoidal_table(positions: &[f64], dim: usize) -> Vec<f32> {
    let half = dim / 2;
    let mut out = Vec::with_capacity(positions.len() * dim);
    for &p in positions {
        let freq = |i: usize| (-(10_000f64.ln()) * i as f64 / half.max(1) as f64).exp();
        out.extend((0..half).map(|i| (p * freq(i)).sin() as f32));
        out.extend((0..half).map(|i| (p * freq(i)).cos() as f32));
        out.extend(std::iter::repeat_n(0.0, dim - 2 * half));
    }
    out
}

/// `sinusoidal` at positions `0..len`, broadcast over a batch: `[1, len, dim]`.
pub fn positions(len: usize, dim: usize, device: &Device) -> Tensor<3> {
    let p: Vec<f64> = (0..len).map(|i| i as f64).collect();
    sinusoidal(&p, dim, device).unsqueeze_dim(0)
}

/// A pre-norm transformer encoder of `layers` layers at the model's width.
pub fn encoder(cfg: &ModelConfig, layers: usize, device: &Device) -> TransformerEncoder {
    TransformerEncoderConfig::new(cfg.hidden, cfg.hidden * cfg.ff_mult, cfg.heads, layers)
        .with_dropout(cfg.dropout)
        .with_norm_first(true)
        .init(device)
}

/// A history `[B, T, D]` cut into patches of `patch` ticks, each linearly embedded, with
/// sinusoidal positions, through a transformer encoder: `[B, T / patch, hidden]`.
#[derive(Module, Debug)]
pub struct PatchEncoder {
    pub embed: Linear,
    pub encoder: TransformerEncoder,
    pub patch: usize,
}

impl PatchEncoder {
    pub fn new(cfg: &ModelConfig, dims: usize, layers: usize, device: &Device) -> PatchEncoder {
        PatchEncoder {
            embed: LinearConfig::new(cfg.patch * dims, cfg.hidden).init(device),
            encoder: encoder(cfg, layers, device),
            patch: cfg.patch,
        }
    }

    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let [b, t, d] = x.dims();
        let tokens = t / self.patch;
        let x = x.reshape([b, tokens, self.patch * d]);
        let x = linear(&self.embed, x);
        let [_, _, h] = x.dims();
        let device = x.device();
        let x = x + positions(tokens, h, &device);
        encode(&self.encoder, x)
    }
}

/// `l` applied to `[B, N, d]` as one product of `B N` rows. burn's `Linear` broadcasts
/// its weight to a batched product of `B` multiplies unless the rows fill its tiles (a
/// multiple of 32), and then takes the weight's gradient as `B` products summed: at patch 1
/// (100 rows a window) every projection of the history encoders went that way. The layer
/// is one operation of the backend (`kernels::linear`), its bias added in the product.
pub fn linear(l: &Linear, x: Tensor<3>) -> Tensor<3> {
    let [b, n, d] = x.dims();
    let x = x.reshape([b * n, d]);
    let y = match &l.bias {
        Some(bias) => linear_rows(x, l.weight.val(), bias.val()),
        None => l.forward(x),
    };
    let [_, out] = y.dims();
    y.reshape([b, n, out])
}

/// Keys and values `[B, M, d]` of one attention's memory.
pub type KeysValues = (Tensor<3>, Tensor<3>);

/// The keys and values `mha` computes from `memory`.
pub fn keys_values(mha: &MultiHeadAttention, memory: Tensor<3>) -> KeysValues {
    (linear(&mha.key, memory.clone()), linear(&mha.value, memory))
}

/// burn's `Dropout` through `kernels::dropout` (burn's flex backend drew a mask one
/// element at a time through a distribution sampler, a fifth of a training step). Active,
/// as burn's, only in a training module on an autodiff device; the seed comes from this
/// thread's dropout stream or the device's generator, so `device.seed` still makes a run
/// repeat.
pub fn dropout<const D: usize>(d: &Dropout, x: Tensor<D>) -> Tensor<D> {
    if !drops(d, &x.device()) {
        return x;
    }
    let seed = next_seed(&x.device());
    dropout_masked(x, Dropping { prob: d.prob, seed })
}

std::thread_local! {
    /// The state of the dropout stream `with_dropout_stream` set on this thread.
    static STREAM: std::cell::Cell<Option<u64>> = const { std::cell::Cell::new(None) };
}

/// The next seed of this thread's dropout stream (`with_dropout_stream`), or one from the
/// device's generator when none is set.
pub fn next_seed(device: &Device) -> u64 {
    STREAM.with(|s| match s.get() {
        Some(state) => {
            let mut stream = SplitMix(state);
            let seed = stream.next_u64();
            s.set(Some(stream.0));
            seed
        }
        None => device_seed(device),
    })
}

/// A seed from the device's generator (what `device.seed` fixes).
pub fn device_seed(device: &Device) -> u64 {
    let bits: Vec<f32> = Tensor::<1>::random([2], Distribution::Default, device)
        .into_data()
        .try_to_vec()
        .unwrap_or_default();
    bits.iter()
        .fold(0u64, |acc, v| (acc << 32) | u64::from(v.to_bits()))
}

/// Runs `f` with the dropout on this thread seeded from a stream of its own, starting at
/// `seed`, instead of the device's shared generator: work run side by side then draws the
/// same masks whatever order the threads reach them in. Nested uses (a thread that steals
/// another task while it waits) restore the outer stream when they end.
pub fn with_dropout_stream<T>(seed: u64, f: impl FnOnce() -> T) -> T {
    struct Restore(Option<u64>);
    impl Drop for Restore {
        fn drop(&mut self) {
            STREAM.set(self.0);
        }
    }
    let _restore = Restore(STREAM.replace(Some(seed)));
    f()
}

/// Whether `d` drops anything on `device`.
fn drops(d: &Dropout, device: &Device) -> bool {
    d.prob > 0.0 && d.training.is_enabled() && device.is_autodiff()
}

/// `mha(query, memory, memory)` where the memory's keys and values are `cached` (when
/// given) followed by those of `tail`: burn's multi-head attention, term for term, with the
/// part of the memory that does not change across a DDIM run projected once. The heads
/// attend in one operation of the backend (`kernels::attention`), its dropout drawn from
/// this thread's stream as `dropout`'s.
pub fn attention(
    mha: &MultiHeadAttention,
    query: Tensor<3>,
    cached: Option<&KeysValues>,
    tail: Tensor<3>,
) -> Tensor<3> {
    let q = linear(&mha.query, query);
    let (mut k, mut v) = keys_values(mha, tail);
    if let Some((ck, cv)) = cached {
        k = Tensor::cat(vec![ck.clone(), k], 1);
        v = Tensor::cat(vec![cv.clone(), v], 1);
    }
    let device = q.device();
    let dropping = match drops(&mha.dropout, &device) {
        true => Dropping {
            prob: mha.dropout.prob,
            seed: next_seed(&device),
        },
        false => Dropping::NONE,
    };
    let context = attention_heads(q, k, v, mha.n_heads, dropping);
    linear(&mha.output, context)
}

/// burn's position-wise feed-forward (its GELU through `kernels::gelu`).
fn feed_forward(ff: &PositionWiseFeedForward, x: Tensor<3>) -> Tensor<3> {
    let x = linear(&ff.linear_inner, x);
    let x = match &ff.activation {
        Activation::Gelu(_) => gelu(x),
        other => other.forward(x),
    };
    linear(&ff.linear_outer, dropout(&ff.dropout, x))
}

/// A pre-norm encoder (burn's `TransformerEncoder` with `norm_first`: each layer's norm_2
/// before self-attention, norm_1 before the feed-forward).
pub fn encode(encoder: &TransformerEncoder, mut x: Tensor<3>) -> Tensor<3> {
    for layer in &encoder.layers {
        let h = layer_norm(&layer.norm_2, x.clone());
        x = x + dropout(&layer.dropout, attention(&layer.mha, h.clone(), None, h));
        let r = feed_forward(&layer.pwff, layer_norm(&layer.norm_1, x.clone()));
        x = x + dropout(&layer.dropout, r);
    }
    x
}

/// One pre-norm decoder layer (burn's `TransformerDecoderLayer` with `norm_first`: its
/// norm_3 before self-attention, norm_1 before cross-attention, norm_2 before the
/// feed-forward), attending to a memory of `cached` keys and values followed by `tail`.
pub fn decoder_layer(
    layer: &TransformerDecoderLayer,
    x: Tensor<3>,
    cached: Option<&KeysValues>,
    tail: Tensor<3>,
) -> Tensor<3> {
    let h = layer_norm(&layer.norm_3, x.clone());
    let x = x + dropout(
        &layer.dropout,
        attention(&layer.self_attn, h.clone(), None, h),
    );
    let r = attention(
        &layer.cross_attn,
        layer_norm(&layer.norm_1, x.clone()),
        cached,
        tail,
    );
    let x = x + dropout(&layer.dropout, r);
    let r = feed_forward(&layer.pwff, layer_norm(&layer.norm_2, x.clone()));
    x + dropout(&layer.dropout, r)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The decoder layer with a cached part of the memory equals burn's layer over the
    /// whole memory.
    #[test]
    fn decoder_layer_with_cached_keys_is_burns_layer() {
        use burn::nn::transformer::{TransformerDecoderConfig, TransformerDecoderInput};
        let device = Device::flex();
        device.seed(3);
        let decoder = TransformerDecoderConfig::new(16, 24, 4, 1)
            .with_norm_first(true)
            .with_dropout(0.0)
            .init(&device);
        let layer = &decoder.layers[0];
        let rand = |shape: [usize; 3]| {
            Tensor::<3>::random(shape, burn::tensor::Distribution::Normal(0.0, 1.0), &device)
        };
        let (x, cached, tail) = (rand([2, 5, 16]), rand([2, 7, 16]), rand([2, 1, 16]));
        let kv = keys_values(&layer.cross_attn, cached.clone());
        let ours = decoder_layer(layer, x.clone(), Some(&kv), tail.clone());
        let memory = Tensor::cat(vec![cached, tail], 1);
        let burns = decoder.forward(TransformerDecoderInput::new(x, memory));
        let diff: f32 = (ours - burns).abs().max().into_scalar();
        assert!(diff < 1e-5, "{diff}");
    }

    /// The encoder written out equals burn's.
    #[test]
    fn encode_is_burns_encoder() {
        use burn::nn::transformer::TransformerEncoderInput;
        let device = Device::flex();
        device.seed(4);
        let enc = TransformerEncoderConfig::new(16, 24, 4, 2)
            .with_norm_first(true)
            .with_dropout(0.0)
            .init(&device);
        let x = Tensor::<3>::random([2, 6, 16], Distribution::Normal(0.0, 1.0), &device);
        let burns = enc.forward(TransformerEncoderInput::new(x.clone()));
        let diff: f32 = (encode(&enc, x) - burns).abs().max().into_scalar();
        assert!(diff < 1e-5, "{diff}");
    }

    /// Dropout drops its share, scales what it keeps, draws a new mask each call, and does
    /// nothing off an autodiff device. (That a seed repeats a mask is not asserted here:
    /// the generator is global and other tests draw from it at the same time.)
    #[test]
    fn dropout_drops_a_share_and_scales_the_rest() {
        let d = burn::nn::DropoutConfig::new(0.25).init();
        let device = Device::flex().autodiff();
        let ones = || Tensor::<2>::ones([100, 1000], &device);
        let values = |t: Tensor<2>| -> Vec<f32> { t.into_data().try_to_vec().unwrap() };
        device.seed(9);
        let a = values(dropout(&d, ones()));
        let zeros = a.iter().filter(|&&v| v == 0.0).count() as f64 / a.len() as f64;
        assert!((zeros - 0.25).abs() < 0.01, "{zeros}");
        assert!(a.iter().all(|&v| v == 0.0 || (v - 4.0 / 3.0).abs() < 1e-6));
        assert!(values(dropout(&d, ones())) != a, "the same mask twice");
        let plain = Device::flex();
        let kept = values(dropout(&d, Tensor::<2>::ones([10, 10], &plain)));
        assert!(kept.iter().all(|&v| v == 1.0));
    }

    /// A stream repeats its masks, whatever ran in between, and a nested stream hands the
    /// outer one back where it left it.
    #[test]
    fn a_dropout_stream_repeats_its_masks() {
        let d = burn::nn::DropoutConfig::new(0.5).init();
        let device = Device::flex().autodiff();
        let mask = || -> Vec<f32> {
            dropout(&d, Tensor::<2>::ones([4, 64], &device))
                .into_data()
                .try_to_vec()
                .unwrap()
        };
        let (a1, a2) = with_dropout_stream(11, || (mask(), mask()));
        let (b1, inner, b2) = with_dropout_stream(11, || {
            let b1 = mask();
            let inner = with_dropout_stream(12, mask);
            (b1, inner, mask())
        });
        assert_eq!((&a1, &a2), (&b1, &b2));
        assert_ne!(a1, a2);
        assert_ne!(inner, a2);
        assert_eq!(with_dropout_stream(12, mask), inner);
    }

    #[test]
    fn sinusoidal_rows_are_sin_then_cos() {
        let t = sinusoidal(&[0.0, 1.0], 4, &Device::flex());
        let v: Vec<f32> = t.into_data().try_to_vec::<f32>().unwrap();
        assert_eq!(&v[..4], &[0.0, 0.0, 1.0, 1.0]);
        assert!((v[4] - 1f32.sin()).abs() < 1e-6);
        assert!((v[5] - 0.01f32.sin()).abs() < 1e-6);
        assert!((v[6] - 1f32.cos()).abs() < 1e-6);
    }
}
