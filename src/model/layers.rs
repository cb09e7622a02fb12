//! Building blocks shared by the encoders and the decoder: sinusoidal embeddings and the
//! patch-embedding transformer encoder used for every 50 Hz history.

use burn::module::Module;
use burn::nn::attention::{MhaInput, MultiHeadAttention};
use burn::nn::transformer::{
    TransformerDecoderLayer, TransformerEncoder, TransformerEncoderConfig, TransformerEncoderInput,
};
use burn::nn::{Linear, LinearConfig};
use burn::tensor::{Device, Tensor, TensorData};

use super::config::ModelConfig;

/// `[len, dim]` sinusoidal table of `positions` (Vaswani et al.): sin on the first half of
/// the features, cos on the second, frequencies from 1 down to 1/10000.
pub fn sinusoidal(positions: &[f64], dim: usize, device: &Device) -> Tensor<2> {
    let half = dim / 2;
    let mut out = Vec::with_capacity(positions.len() * dim);
    for &p in positions {
        let freq = |i: usize| (-(10_000f64.ln()) * i as f64 / half.max(1) as f64).exp();
        out.extend((0..half).map(|i| (p * freq(i)).sin() as f32));
        out.extend((0..half).map(|i| (p * freq(i)).cos() as f32));
        out.extend(std::iter::repeat_n(0.0, dim - 2 * half));
    }
    Tensor::from_data(TensorData::new(out, [positions.len(), dim]), device)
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
        let x = self.embed.forward(x);
        let [_, _, h] = x.dims();
        let device = x.device();
        let x = x + positions(tokens, h, &device);
        self.encoder.forward(TransformerEncoderInput::new(x))
    }
}

/// `[B, N, d]` to the heads of `mha`: `[B, heads, N, d_k]`.
pub fn split_heads(mha: &MultiHeadAttention, x: Tensor<3>) -> Tensor<4> {
    let [b, n, _] = x.dims();
    x.reshape([b, n, mha.n_heads, mha.d_k]).swap_dims(1, 2)
}

/// Keys and values of one attention's memory, split into heads.
pub type KeysValues = (Tensor<4>, Tensor<4>);

/// The keys and values `mha` computes from `memory`.
pub fn keys_values(mha: &MultiHeadAttention, memory: Tensor<3>) -> KeysValues {
    (
        split_heads(mha, mha.key.forward(memory.clone())),
        split_heads(mha, mha.value.forward(memory)),
    )
}

/// `mha(query, memory, memory)` with the memory's keys and values given as the
/// concatenation of `cached` and those of `tail`: burn's multi-head attention, term for
/// term, with the part of the memory that does not change across a DDIM run projected once.
fn attend_cached(
    mha: &MultiHeadAttention,
    query: Tensor<3>,
    cached: Option<&KeysValues>,
    tail: Tensor<3>,
) -> Tensor<3> {
    let [b, n, d] = query.dims();
    let q = split_heads(mha, mha.query.forward(query));
    let (mut k, mut v) = keys_values(mha, tail);
    if let Some((ck, cv)) = cached {
        k = Tensor::cat(vec![ck.clone(), k], 2);
        v = Tensor::cat(vec![cv.clone(), v], 2);
    }
    let scores = q.matmul(k.transpose()).div_scalar((mha.d_k as f32).sqrt());
    let weights = mha
        .dropout
        .forward(burn::tensor::activation::softmax(scores, 3));
    let context = weights.matmul(v).swap_dims(1, 2).reshape([b, n, d]);
    mha.output.forward(context)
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
    let r = layer
        .self_attn
        .forward(MhaInput::self_attn(layer.norm_3.forward(x.clone())))
        .context;
    let x = x + layer.dropout.forward(r);
    let r = attend_cached(
        &layer.cross_attn,
        layer.norm_1.forward(x.clone()),
        cached,
        tail,
    );
    let x = x + layer.dropout.forward(r);
    let r = layer.pwff.forward(layer.norm_2.forward(x.clone()));
    x + layer.dropout.forward(r)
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
