//! Building blocks shared by the encoders and the decoder: sinusoidal embeddings and the
//! patch-embedding transformer encoder used for every 50 Hz history.

use burn::module::Module;
use burn::nn::transformer::{
    TransformerEncoder, TransformerEncoderConfig, TransformerEncoderInput,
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

#[cfg(test)]
mod tests {
    use super::*;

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
