//! DINOv2 (Oquab et al., 2023) as Hugging Face's `Dinov2Model` lays it out, frozen: a
//! backbone of `soccerdata embed`, whose feature of a frame is its CLS token after the
//! final layer norm (384 floats for ViT-S/14, `facebook/dinov2-small`), the token
//! SoccerDiffusion's later schema stores.
//!
//! The sizes come from the weights (width, depth, patch, position grid); the heads are
//! width / 64, as in every DINOv2 release. The position embeddings, learned for a
//! 37 x 37 grid (518 px), are resized to the frame's grid once, at load, by the bicubic
//! interpolation `transformers` applies on every call.

use std::path::Path;

use burn::module::{Module, Param};
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::{LayerNorm, LayerNormConfig, Linear, LinearConfig};
use burn::store::{KeyRemapper, ModuleSnapshot, PyTorchToBurnAdapter, SafetensorsStore};
use burn::tensor::activation::{gelu, softmax};
use burn::tensor::{Device, Tensor, TensorData};

use crate::model::ModelError;

/// Width of every head (all DINOv2 releases: ViT-S 6 heads of 384, B 12 of 768, ...).
const HEAD_DIMS: usize = 64;

/// `transformers`' layer-norm epsilon for DINOv2.
const EPSILON: f64 = 1e-6;

/// One pre-norm transformer layer, each branch scaled by its learned per-channel factor.
#[derive(Module, Debug)]
pub struct Layer {
    norm1: LayerNorm,
    query: Linear,
    key: Linear,
    value: Linear,
    out: Linear,
    scale1: Param<Tensor<1>>,
    norm2: LayerNorm,
    fc1: Linear,
    fc2: Linear,
    scale2: Param<Tensor<1>>,
}

#[derive(Module, Debug)]
pub struct Dinov2 {
    patch: Conv2d,
    cls: Param<Tensor<3>>,
    /// `[1, 1 + grid², width]`: the CLS token's, then the patches' row by row.
    positions: Param<Tensor<3>>,
    layers: Vec<Layer>,
    norm: LayerNorm,
    heads: usize,
}

/// The sizes a weights file holds.
struct Sizes {
    width: usize,
    hidden: usize,
    patch: usize,
    positions: usize,
    depth: usize,
}

impl Dinov2 {
    /// The weights in `path` (safetensors, `Dinov2Model`'s state dict names), with the
    /// position embeddings resized for `side` x `side` frames.
    pub fn load(path: &Path, side: usize) -> Result<Dinov2, ModelError> {
        let bytes = std::fs::read(path).map_err(|e| ModelError::io(path, e))?;
        let s = sizes(&bytes).map_err(|e| ModelError::checkpoint(path, e))?;
        let device = crate::model::cpu();
        let mut net = Dinov2::new(&s, &device);
        let remap = KeyRemapper::from_patterns(vec![
            (r"^embeddings\.patch_embeddings\.projection\.", "patch."),
            (r"^embeddings\.cls_token$", "cls"),
            (r"^embeddings\.position_embeddings$", "positions"),
            (r"^encoder\.layer\.", "layers."),
            (r"\.attention\.attention\.(query|key|value)\.", ".$1."),
            (r"\.attention\.output\.dense\.", ".out."),
            (r"\.layer_scale([12])\.lambda1$", ".scale$1"),
            (r"\.mlp\.(fc[12])\.", ".$1."),
            (r"^layernorm\.", "norm."),
        ])
        .map_err(|e| ModelError::checkpoint(path, e))?;
        let mut store = SafetensorsStore::from_bytes(Some(bytes))
            .with_from_adapter(PyTorchToBurnAdapter)
            .remap(remap)
            .allow_partial(true);
        let result = net
            .load_from(&mut store)
            .map_err(|e| ModelError::checkpoint(path, e))?;
        if !result.missing.is_empty() || !result.errors.is_empty() {
            return Err(ModelError::checkpoint(
                path,
                format!(
                    "not a Dinov2Model state dict: {} tensors missing (first {:?}), {} errors",
                    result.missing.len(),
                    result.missing.first().map(|m| &m.0),
                    result.errors.len()
                ),
            ));
        }
        let grid = side / s.patch;
        net.positions = Param::from_tensor(resized_positions(net.positions.val(), grid));
        Ok(net)
    }

    fn new(s: &Sizes, device: &Device) -> Dinov2 {
        let norm = || {
            LayerNormConfig::new(s.width)
                .with_epsilon(EPSILON)
                .init(device)
        };
        let linear = |i, o| LinearConfig::new(i, o).init(device);
        let ones = || Param::from_tensor(Tensor::ones([s.width], device));
        Dinov2 {
            patch: Conv2dConfig::new([3, s.width], [s.patch, s.patch])
                .with_stride([s.patch, s.patch])
                .init(device),
            cls: Param::from_tensor(Tensor::zeros([1, 1, s.width], device)),
            positions: Param::from_tensor(Tensor::zeros([1, s.positions, s.width], device)),
            layers: (0..s.depth)
                .map(|_| Layer {
                    norm1: norm(),
                    query: linear(s.width, s.width),
                    key: linear(s.width, s.width),
                    value: linear(s.width, s.width),
                    out: linear(s.width, s.width),
                    scale1: ones(),
                    norm2: norm(),
                    fc1: linear(s.width, s.hidden),
                    fc2: linear(s.hidden, s.width),
                    scale2: ones(),
                })
                .collect(),
            norm: norm(),
            heads: (s.width / HEAD_DIMS).max(1),
        }
    }

    /// Floats per feature (the CLS token's width).
    pub fn width(&self) -> usize {
        self.cls.val().dims()[2]
    }

    /// ImageNet-normalised frames `[N, 3, side, side]` to their CLS tokens `[N, width]`.
    pub fn forward(&self, pixels: Tensor<4>) -> Tensor<2> {
        let x = self.patch.forward(pixels);
        let [n, w, gh, gw] = x.dims();
        let x = x.reshape([n, w, gh * gw]).swap_dims(1, 2);
        let cls = self.cls.val().repeat_dim(0, n);
        let mut x = Tensor::cat(vec![cls, x], 1) + self.positions.val();
        for layer in &self.layers {
            x = layer.forward(x, self.heads);
        }
        self.norm.forward(x).narrow(1, 0, 1).reshape([n, w])
    }
}

impl Layer {
    fn forward(&self, x: Tensor<3>, heads: usize) -> Tensor<3> {
        let [n, t, w] = x.dims();
        let h = self.norm1.forward(x.clone());
        let split = |l: &Linear| {
            l.forward(h.clone())
                .reshape([n, t, heads, w / heads])
                .swap_dims(1, 2)
        };
        let (q, k, v) = (split(&self.query), split(&self.key), split(&self.value));
        let scores = q.matmul(k.transpose()) / ((w / heads) as f64).sqrt();
        let context = softmax(scores, 3)
            .matmul(v)
            .swap_dims(1, 2)
            .reshape([n, t, w]);
        let scale = |s: &Param<Tensor<1>>| s.val().reshape([1, 1, w]);
        let x = self.out.forward(context) * scale(&self.scale1) + x;
        let m = self
            .fc2
            .forward(gelu(self.fc1.forward(self.norm2.forward(x.clone()))));
        m * scale(&self.scale2) + x
    }
}

/// The sizes of the `Dinov2Model` whose weights `bytes` holds.
fn sizes(bytes: &[u8]) -> Result<Sizes, String> {
    let (_, meta) = safetensors::SafeTensors::read_metadata(bytes).map_err(|e| e.to_string())?;
    let shape = |name: &str| -> Result<Vec<usize>, String> {
        meta.info(name)
            .map(|i| i.shape.clone())
            .ok_or_else(|| format!("no tensor {name}: not a Dinov2Model state dict"))
    };
    let cls = shape("embeddings.cls_token")?;
    let patch = shape("embeddings.patch_embeddings.projection.weight")?;
    let positions = shape("embeddings.position_embeddings")?;
    let fc1 = shape("encoder.layer.0.mlp.fc1.weight")?;
    let depth = (0..)
        .take_while(|i| {
            meta.info(&format!("encoder.layer.{i}.norm1.weight"))
                .is_some()
        })
        .count();
    match (&cls[..], &patch[..], &positions[..], &fc1[..]) {
        ([1, 1, w], [w2, 3, p, p2], [1, n, w3], [hidden, w4])
            if w == w2 && w == w3 && w == w4 && p == p2 && *p > 0 =>
        {
            Ok(Sizes {
                width: *w,
                hidden: *hidden,
                patch: *p,
                positions: *n,
                depth,
            })
        }
        _ => Err(format!(
            "tensor shapes of no DINOv2: cls {cls:?}, patch {patch:?}, positions {positions:?}, fc1 {fc1:?}"
        )),
    }
}

/// `positions` (`[1, 1 + g², width]`) with its patch grid resized to `grid` x `grid` as
/// `transformers` does it: `torch.nn.functional.interpolate(mode="bicubic",
/// align_corners=False)` to the new size (Keys' cubic with a = -0.75, source pixel
/// `(i + 0.5) * in / out - 0.5`, edges repeated), computed in f64.
fn resized_positions(positions: Tensor<3>, grid: usize) -> Tensor<3> {
    let [_, n, w] = positions.dims();
    let g = ((n - 1) as f64).sqrt().round() as usize;
    if g == grid {
        return positions;
    }
    let device = positions.device();
    let p = crate::model::kernels::host::host(positions);
    // Per output index, four source indices and their weights.
    let taps = |out: usize| -> Vec<([usize; 4], [f64; 4])> {
        let scale = g as f64 / out as f64;
        (0..out)
            .map(|i| {
                let x = (i as f64 + 0.5) * scale - 0.5;
                let x0 = x.floor();
                let t = x - x0;
                let at = |d: i64| (x0 as i64 + d).clamp(0, g as i64 - 1) as usize;
                ([at(-1), at(0), at(1), at(2)], cubic_weights(t))
            })
            .collect()
    };
    let rows = taps(grid);
    let mut out = vec![0f32; (1 + grid * grid) * w];
    out[..w].copy_from_slice(&p[..w]);
    let patch = |y: usize, x: usize, c: usize| p[(1 + y * g + x) * w + c] as f64;
    for (oy, (ys, wy)) in rows.iter().enumerate() {
        for (ox, (xs, wx)) in rows.iter().enumerate() {
            for c in 0..w {
                let mut v = 0.0;
                for (y, a) in ys.iter().zip(wy) {
                    for (x, b) in xs.iter().zip(wx) {
                        v += a * b * patch(*y, *x, c);
                    }
                }
                out[(1 + oy * grid + ox) * w + c] = v as f32;
            }
        }
    }
    Tensor::from_data(TensorData::new(out, [1, 1 + grid * grid, w]), &device)
}

/// Keys' cubic convolution weights (a = -0.75, PyTorch's) of the four taps around a
/// point `t` past the second.
fn cubic_weights(t: f64) -> [f64; 4] {
    const A: f64 = -0.75;
    let near = |x: f64| ((A + 2.0) * x - (A + 3.0)) * x * x + 1.0;
    let far = |x: f64| ((A * x - 5.0 * A) * x + 8.0 * A) * x - 4.0 * A;
    [far(t + 1.0), near(t), near(1.0 - t), far(2.0 - t)]
}

#[cfg(test)]
mod tests {
    #[test]
    fn cubic_weights_sum_to_one_and_interpolate() {
        for t in [0.0, 0.25, 0.5, 0.9] {
            let w = super::cubic_weights(t);
            assert!((w.iter().sum::<f64>() - 1.0).abs() < 1e-12, "{w:?}");
        }
        assert_eq!(super::cubic_weights(0.0), [0.0, 1.0, 0.0, 0.0]);
    }
}
