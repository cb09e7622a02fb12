//! The per-frame part of the image encoder at inference time, for one new camera frame.
//!
//! The same function as [`ImageEncoder::frame_features`] on the CPU device (a test holds the
//! two equal on every preset), computed the way a frame at a time wants it: every batch norm
//! folded into the convolution before it (at inference a batch norm is a per-channel scale
//! and shift), maps kept channels-last so that a convolution is one matrix multiply of
//! patches (im2col) by weights packed once ([`PackedLinear`]), or, for the 3x3 convolutions
//! of stride one, products of Winograd-transformed blocks ([`Winograd`]); the residual and
//! the ReLU applied to each tile of the product while it is still in cache. burn's
//! convolution repacks the weights, converts the layout and scatters the product on every
//! call.

use burn::nn::conv::Conv2d;
use burn::nn::{BatchNorm, PaddingConfig2d};
use rayon::prelude::*;

use crate::model::kernels::host::host;
use crate::model::kernels::packed::PackedLinear;
use crate::model::kernels::winograd::{epilogue, Winograd};
use crate::model::network::net::ImageEncoder;
use crate::model::network::resnet::{BasicBlock, ResNet18};

/// A channels-last feature map of one frame: `data[(y * w + x) * c + channel]`.
struct Map {
    h: usize,
    w: usize,
    c: usize,
    data: Vec<f32>,
}

/// A convolution with its batch norm folded in.
struct Conv {
    k: usize,
    stride: usize,
    pad: usize,
    cin: usize,
    cout: usize,
    weight: Kernel,
}

/// How a convolution multiplies.
enum Kernel {
    /// Patches `[k * k * cin]` (ky, kx, channel order) times packed weights
    /// `[k * k * cin, cout]`, plus the bias.
    Patches(PackedLinear),
    /// 3x3, stride one, padding one: 2.25x fewer multiplies.
    Winograd(Winograd),
}

impl Conv {
    /// `conv` (weights `[cout, cin, k, k]`, square, symmetric padding), then `bn` if given.
    fn fold(conv: &Conv2d, bn: Option<&BatchNorm>) -> Conv {
        let [cout, cin, k, _] = conv.weight.dims();
        let w = host(conv.weight.val());
        let mut bias = conv
            .bias
            .as_ref()
            .map(|b| host(b.val()))
            .unwrap_or_else(|| vec![0.0; cout]);
        let mut scale = vec![1.0f32; cout];
        if let Some(bn) = bn {
            let gamma = host(bn.gamma.val());
            let beta = host(bn.beta.val());
            let mean = host(bn.running_mean.value());
            let var = host(bn.running_var.value());
            for o in 0..cout {
                let s = gamma[o] / (var[o] + bn.epsilon as f32).sqrt();
                scale[o] = s;
                bias[o] = (bias[o] - mean[o]) * s + beta[o];
            }
        }
        let stride = conv.stride[0];
        let pad = match conv.padding {
            PaddingConfig2d::Valid => 0,
            // ResNet's convolutions pad the same on every side.
            PaddingConfig2d::Explicit(top, ..) => top,
            PaddingConfig2d::Same => k / 2,
        };
        let weight = if (k, stride, pad) == (3, 1, 1) {
            let scaled: Vec<f32> = w
                .chunks_exact(cin * k * k)
                .zip(&scale)
                .flat_map(|(filters, s)| filters.iter().map(move |v| v * s))
                .collect();
            Kernel::Winograd(Winograd::new(&scaled, cin, cout, Some(&bias)))
        } else {
            let mut weight = vec![0.0; k * k * cin * cout];
            for t in 0..k * k {
                for i in 0..cin {
                    for o in 0..cout {
                        weight[(t * cin + i) * cout + o] = w[(o * cin + i) * k * k + t] * scale[o];
                    }
                }
            }
            Kernel::Patches(PackedLinear::new(&weight, k * k * cin, cout, Some(&bias)))
        };
        Conv {
            k,
            stride,
            pad,
            cin,
            cout,
            weight,
        }
    }

    fn out_size(&self, n: usize) -> usize {
        (n + 2 * self.pad - self.k) / self.stride + 1
    }

    /// The convolution of `x`, plus `residual` (same shape as the output) if given, then
    /// a ReLU if asked.
    fn forward(&self, x: &Map, residual: Option<&Map>, relu: bool) -> Map {
        let (oh, ow) = (self.out_size(x.h), self.out_size(x.w));
        let weight = match &self.weight {
            Kernel::Patches(weight) => weight,
            Kernel::Winograd(conv) => {
                let residual = residual.map(|r| &r.data[..]);
                return Map {
                    h: oh,
                    w: ow,
                    c: self.cout,
                    data: conv.forward(&x.data, (x.h, x.w), residual, relu),
                };
            }
        };
        let rows = oh * ow;
        let depth = self.k * self.k * self.cin;
        let mut out = vec![0.0f32; rows * self.cout];
        // Rows per tile: a tile's patches stay in L2 (about 256 KiB of them), and a map of
        // at least two tiles is shared out over the cores tile by tile; a smaller one is
        // one product that the multiply itself splits.
        let tile = (65536 / depth).clamp(16, 512);
        let split = rows >= 2 * tile;
        let direct = self.k == 1 && self.stride == 1;
        let run = |first: usize, dst: &mut [f32], patches: &mut Vec<f32>| {
            let n = dst.len() / self.cout;
            let lhs = if direct {
                &x.data[first * self.cin..(first + n) * self.cin]
            } else {
                patches.resize(n * depth, 0.0);
                self.im2col(x, ow, first, patches);
                &patches[..]
            };
            weight.forward_into(lhs, dst);
            let residual = residual.map(|r| &r.data[first * self.cout..(first + n) * self.cout]);
            epilogue(dst, None, residual, relu);
        };
        if split {
            out.par_chunks_mut(tile * self.cout)
                .enumerate()
                .for_each_init(Vec::new, |patches, (t, dst)| run(t * tile, dst, patches));
        } else {
            run(0, &mut out, &mut Vec::new());
        }
        Map {
            h: oh,
            w: ow,
            c: self.cout,
            data: out,
        }
    }

    /// The patches under output positions `first..`, one row each, `(ky, kx, channel)`
    /// order, zeros where a patch hangs over the border.
    fn im2col(&self, x: &Map, ow: usize, first: usize, patches: &mut [f32]) {
        let depth = self.k * self.k * self.cin;
        for (r, row) in patches.chunks_exact_mut(depth).enumerate() {
            let (oy, ox) = ((first + r) / ow, (first + r) % ow);
            for ky in 0..self.k {
                let y = (oy * self.stride + ky) as isize - self.pad as isize;
                let line = &mut row[ky * self.k * self.cin..(ky + 1) * self.k * self.cin];
                if y < 0 || y >= x.h as isize {
                    line.fill(0.0);
                    continue;
                }
                let x0 = (ox * self.stride) as isize - self.pad as isize;
                if x0 >= 0 && x0 as usize + self.k <= x.w {
                    // The patch's line lies inside the map: one contiguous run.
                    let at = (y as usize * x.w + x0 as usize) * x.c;
                    line.copy_from_slice(&x.data[at..at + self.k * self.cin]);
                    continue;
                }
                for kx in 0..self.k {
                    let xx = x0 + kx as isize;
                    let dst = &mut line[kx * self.cin..(kx + 1) * self.cin];
                    if xx < 0 || xx >= x.w as isize {
                        dst.fill(0.0);
                    } else {
                        let at = (y as usize * x.w + xx as usize) * x.c;
                        dst.copy_from_slice(&x.data[at..at + self.cin]);
                    }
                }
            }
        }
    }
}

struct Block {
    conv1: Conv,
    conv2: Conv,
    downsample: Option<Conv>,
}

impl Block {
    fn fold(b: &BasicBlock) -> Block {
        Block {
            conv1: Conv::fold(&b.conv1, Some(&b.bn1)),
            conv2: Conv::fold(&b.conv2, Some(&b.bn2)),
            downsample: b
                .downsample
                .as_ref()
                .map(|d| Conv::fold(&d.conv, Some(&d.bn))),
        }
    }

    fn forward(&self, x: Map) -> Map {
        let identity = self.downsample.as_ref().map(|d| d.forward(&x, None, false));
        let y = self.conv1.forward(&x, None, true);
        self.conv2
            .forward(&y, Some(identity.as_ref().unwrap_or(&x)), true)
    }
}

/// ResNet-18 and the frame head of an [`ImageEncoder`], folded for inference.
pub struct FrameEncoder {
    stem: Conv,
    blocks: Vec<Block>,
    /// SoccerDiffusion's 1x1 conv head; `None`: the average pool.
    squeeze: Option<Conv>,
}

impl FrameEncoder {
    /// The encoder's weights as they are now (later training does not reach this copy);
    /// `None` for a frozen backbone's encoder, which has no ResNet-18 of its own.
    pub fn new(encoder: &ImageEncoder) -> Option<FrameEncoder> {
        Some(FrameEncoder {
            squeeze: encoder.squeeze.as_ref().map(|c| Conv::fold(c, None)),
            ..FrameEncoder::pooled(encoder.backbone.as_ref()?)
        })
    }

    /// ResNet-18 alone, to its 512 globally average-pooled features (torchvision's
    /// `resnet18` with `fc` left out).
    pub fn pooled(r: &ResNet18) -> FrameEncoder {
        let blocks = r.layer1.iter().chain(&r.layer2).chain(&r.layer3);
        FrameEncoder {
            stem: Conv::fold(&r.conv1, Some(&r.bn1)),
            blocks: blocks.chain(&r.layer4).map(Block::fold).collect(),
            squeeze: None,
        }
    }

    /// One frame, ImageNet-normalised `[3, side, side]` (channel planes), to its features:
    /// what `ImageEncoder::frame_features` gives for it.
    pub fn features(&self, chw: &[f32], side: usize) -> Vec<f32> {
        // Its ~60 parallel steps from one worker, not each handed over from the caller.
        crate::model::on_workers(|| self.features_here(chw, side))
    }

    fn features_here(&self, chw: &[f32], side: usize) -> Vec<f32> {
        let plane = side * side;
        let mut data = vec![0.0; plane * 3];
        for (p, px) in data.chunks_exact_mut(3).enumerate() {
            for (c, v) in px.iter_mut().enumerate() {
                *v = chw[c * plane + p];
            }
        }
        let x = Map {
            h: side,
            w: side,
            c: 3,
            data,
        };
        let mut x = max_pool(&self.stem.forward(&x, None, true));
        for block in &self.blocks {
            x = block.forward(x);
        }
        let positions = x.h * x.w;
        match &self.squeeze {
            None => {
                let mut mean = vec![0.0; x.c];
                for px in x.data.chunks_exact(x.c) {
                    mean.iter_mut().zip(px).for_each(|(m, v)| *m += v);
                }
                mean.iter_mut().for_each(|m| *m /= positions as f32);
                mean
            }
            // Flattened channel by channel, as the `[c, h, w]` map is.
            Some(conv) => {
                let y = conv.forward(&x, None, false);
                let mut flat = vec![0.0; y.data.len()];
                for (p, px) in y.data.chunks_exact(y.c).enumerate() {
                    for (c, v) in px.iter().enumerate() {
                        flat[c * positions + p] = *v;
                    }
                }
                flat
            }
        }
    }
}

/// ResNet-18's 3x3 max pool, stride 2, padding 1 (the padding never wins: inputs follow a
/// ReLU, and every window holds at least one real value).
fn max_pool(x: &Map) -> Map {
    let (oh, ow) = ((x.h + 2 - 3) / 2 + 1, (x.w + 2 - 3) / 2 + 1);
    let mut data = vec![f32::NEG_INFINITY; oh * ow * x.c];
    for (o, dst) in data.chunks_exact_mut(x.c).enumerate() {
        let (oy, ox) = (o / ow, o % ow);
        for y in (oy * 2).saturating_sub(1)..(oy * 2 + 2).min(x.h) {
            for xx in (ox * 2).saturating_sub(1)..(ox * 2 + 2).min(x.w) {
                let src = &x.data[(y * x.w + xx) * x.c..][..x.c];
                dst.iter_mut().zip(src).for_each(|(d, s)| *d = d.max(*s));
            }
        }
    }
    Map {
        h: oh,
        w: ow,
        c: x.c,
        data,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::network::config::Config;
    use burn::module::RunningState;
    use burn::tensor::{Device, Distribution, Tensor};

    /// Running statistics unlike the initial ones (mean 0, variance 1 would fold to a
    /// no-op and hide a mistake in the folding).
    fn perturb(bn: &mut BatchNorm, device: &Device) {
        let [c] = bn.gamma.dims();
        let rand = |lo, hi| Tensor::<1>::random([c], Distribution::Uniform(lo, hi), device);
        bn.running_mean = RunningState::new(rand(-0.5, 0.5));
        bn.running_var = RunningState::new(rand(0.5, 2.0));
        bn.gamma = bn.gamma.clone().map(|g| g * rand(0.5, 1.5));
        bn.beta = bn.beta.clone().map(|b| b + rand(-0.2, 0.2));
    }

    /// On every preset, the folded encoder gives what the network's own layers give.
    #[test]
    fn folded_frame_features_are_the_networks() {
        let device = crate::model::cpu();
        for name in Config::PRESETS {
            device.seed(5);
            let mut cfg = Config::preset(name).expect("preset").model;
            // The backbone is the same on every preset; a smaller frame keeps the test
            // quick and still has a border at every stage (odd sizes included).
            cfg.image_size = 72;
            let mut enc = ImageEncoder::new(&cfg, &device);
            let r = enc.backbone.as_mut().expect("a trained backbone");
            perturb(&mut r.bn1, &device);
            for b in r
                .layer1
                .iter_mut()
                .chain(&mut r.layer2)
                .chain(&mut r.layer3)
                .chain(&mut r.layer4)
            {
                perturb(&mut b.bn1, &device);
                perturb(&mut b.bn2, &device);
                if let Some(d) = &mut b.downsample {
                    perturb(&mut d.bn, &device);
                }
            }
            let side = cfg.image_size as usize;
            let pixels =
                Tensor::<4>::random([1, 3, side, side], Distribution::Normal(0.0, 1.0), &device);
            let chw = host(pixels.clone());
            let theirs = host(enc.frame_features(pixels));
            let ours = FrameEncoder::new(&enc)
                .expect("a trained backbone")
                .features(&chw, side);
            assert_eq!(ours.len(), cfg.frame_features(), "{name}");
            let scale = theirs.iter().fold(0f32, |m, v| m.max(v.abs()));
            let diff = ours
                .iter()
                .zip(&theirs)
                .fold(0f32, |m, (a, b)| m.max((a - b).abs()));
            assert!(
                scale > 0.0 && diff <= 1e-4 * scale,
                "{name}: {diff} of {scale}"
            );
        }
    }
}
