//! Dropout as one operation of the backend with its own backward pass, its mask drawn
//! where it is used (from a seed, twice, instead of stored): every dropout of the
//! transformers in training. Drawn on the host as a tensor and multiplied in, a mask took
//! a loop, an allocation and a multiply each way.

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::autodiff::Autodiff;
use burn::backend::flex::Flex;
use burn::backend::tensor::FloatTensor;
use burn::backend::{backend_extension, Backend, Dispatch, TensorMetadata};
use burn::tensor::{DType, Tensor, TensorData};
use rayon::prelude::*;

use super::flex_host::{contiguous, f32s, tensor};
use super::vector_math::map_indexed;
use crate::rng::SplitMix;

/// A 32-bit integer hash, a bijection whose output bits each depend on every input bit (Chris
/// Wellons' `lowbias32`).
#[inline(always)]
fn hash32(mut x: u32) -> u32 {
    x ^= x >> 16;
    x = x.wrapping_mul(0x7feb_352d);
    x ^= x >> 15;
    x = x.wrapping_mul(0x846c_a68b);
    x ^ (x >> 16)
}

/// Elements per block of the mask (and per rayon task): each block draws from a stream of
/// its own, so blocks are drawn in any order.
const BLOCK: usize = 1 << 14;

/// A dropout: each element kept with probability `1 - prob` and scaled by `1 / (1 -
/// prob)`, the mask drawn from `seed` in blocks. `prob` 0 drops nothing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Dropping {
    pub prob: f64,
    pub seed: u64,
}

impl Dropping {
    pub const NONE: Dropping = Dropping { prob: 0.0, seed: 0 };

    pub fn active(self) -> bool {
        self.prob > 0.0
    }

    /// `out[i] = x[i] · mask[i]` for the mask of block `block`: 0 or the scale, the top 16
    /// bits of a hash of the element's index and the block's key (the probability resolved
    /// to 1/65536). A hash of the index rather than a generator's stream, so that the loop
    /// has no state from element to element and runs eight elements an instruction; and
    /// without a branch, as whether an element is kept is a coin flip a branch would
    /// mispredict half the time (drawn from SplitMix a word at a time, with a branch, the
    /// masks were 6% of a training step).
    pub fn apply(self, block: usize, x: &[f32], out: &mut [f32]) {
        let threshold = (self.prob * 65536.0).round() as u32;
        let scale = (1.0 / (1.0 - self.prob)) as f32;
        let key = SplitMix(self.seed ^ (block as u64 + 1).wrapping_mul(0xA24B_AED4_963E_E407))
            .next_u64() as u32;
        map_indexed(x, out, |i, x| {
            let h = hash32(key ^ (i as u32).wrapping_mul(0x9E37_79B9));
            x * (scale * f32::from(u8::from(h >> 16 >= threshold)))
        });
    }

    /// The masks of `blocks` blocks of `len`, `[blocks, len]`: ones through [`apply`](Dropping::apply).
    pub fn masks(self, blocks: usize, len: usize) -> Vec<f32> {
        let ones = vec![1f32; len];
        let mut out = vec![0f32; blocks * len];
        for (block, m) in out.chunks_mut(len.max(1)).enumerate() {
            self.apply(block, &ones, m);
        }
        out
    }

    /// `x` times the mask, `x`'s elements in blocks of [`BLOCK`] over rayon's threads.
    fn apply_all(self, x: &[f32]) -> Vec<f32> {
        let mut out = vec![0f32; x.len()];
        out.par_chunks_mut(BLOCK)
            .zip(x.par_chunks(BLOCK))
            .enumerate()
            .for_each(|(block, (o, x))| self.apply(block, x, o));
        out
    }
}

/// The operation on each backend. The default body multiplies by the masks as a tensor
/// (it serves backends without a kernel of their own); Flex has its kernel below. The
/// backward pass is the same operation on the gradient.
#[backend_extension(Flex, Autodiff, Cube: cfg(feature = "cuda"))]
pub trait DropoutBackend: Backend {
    /// `x` times the mask of `dropping` (blocks of [`BLOCK`] elements in order).
    fn dropout_masked(x: FloatTensor<Self>, dropping: Dropping) -> FloatTensor<Self> {
        by_tensor::<Self>(x, dropping)
    }
}

/// `x` times the masks as a tensor of burn's.
fn by_tensor<B: Backend>(x: FloatTensor<B>, dropping: Dropping) -> FloatTensor<B> {
    let shape = x.shape();
    let n = shape.num_elements();
    let mut masks = dropping.masks(n.div_ceil(BLOCK), BLOCK);
    masks.truncate(n);
    let mask = B::float_from_data(TensorData::new(masks, shape), &x.device());
    B::float_mul(x, mask)
}

#[cfg(feature = "cuda")]
impl DropoutBackend for burn::backend::Cube {}

/// `x` with `dropping`'s mask, through this operation on every device.
pub fn dropout_masked<const D: usize>(x: Tensor<D>, dropping: Dropping) -> Tensor<D> {
    Tensor::from_dispatch(<Dispatch as DropoutBackend>::dropout_masked(
        x.into_dispatch(),
        dropping,
    ))
}

#[derive(Debug)]
struct DropoutMasked(Dropping);

impl<B: Backend + DropoutBackend> Backward<B, 1> for DropoutMasked {
    type State = ();

    fn backward(self, ops: Ops<Self::State, 1>, grads: &mut Gradients, _: &mut Checkpointer) {
        let [node_x] = ops.parents;
        let grad = grads.consume::<B>(&ops.node);
        if let Some(node) = node_x {
            grads.register::<B>(node.id, B::dropout_masked(grad, self.0));
        }
    }
}

impl<B: Backend + DropoutBackend, C: CheckpointStrategy> DropoutBackend for Autodiff<B, C> {
    fn dropout_masked(x: FloatTensor<Self>, dropping: Dropping) -> FloatTensor<Self> {
        let prep = DropoutMasked(dropping)
            .prepare::<C>([x.node()])
            .compute_bound()
            .stateful();
        match prep {
            OpsKind::Tracked(prep) => {
                let y = B::dropout_masked(x.primitive().clone(), dropping);
                prep.finish((), y)
            }
            OpsKind::UnTracked(prep) => {
                prep.finish(B::dropout_masked(x.into_primitive(), dropping))
            }
        }
    }
}

impl DropoutBackend for Flex {
    fn dropout_masked(x: FloatTensor<Self>, dropping: Dropping) -> FloatTensor<Self> {
        if x.dtype() != DType::F32 {
            return by_tensor::<Self>(x, dropping);
        }
        let shape = x.shape();
        let x = contiguous(x);
        tensor(dropping.apply_all(f32s(&x)), shape)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::Device;

    /// A mask keeps its share, scaled, and differs from block to block.
    #[test]
    fn masks_keep_their_share() {
        let d = Dropping { prob: 0.2, seed: 9 };
        let masks = d.masks(2, 50_000);
        let (a, b) = masks.split_at(50_000);
        let kept = a.iter().filter(|&&m| m > 0.0).count() as f64 / a.len() as f64;
        assert!((kept - 0.8).abs() < 0.01, "{kept}");
        assert!(a.iter().all(|&m| m == 0.0 || (m - 1.25).abs() < 1e-6));
        assert_ne!(a, b);
    }

    /// On an autodiff device the output is the input times the blocks' masks, and the
    /// gradient the output's gradient times the same masks, over several blocks.
    #[test]
    fn the_gradient_takes_the_same_mask() {
        let device = Device::flex().autodiff();
        let d = Dropping { prob: 0.3, seed: 4 };
        let n = 3 * BLOCK + 17;
        let values: Vec<f32> = (0..n).map(|i| 1.0 + (i % 7) as f32).collect();
        let x =
            Tensor::<1>::from_data(TensorData::new(values.clone(), [n]), &device).require_grad();
        let y = dropout_masked(x.clone(), d);
        let mut masks = d.masks(n.div_ceil(BLOCK), BLOCK);
        masks.truncate(n);
        let got: Vec<f32> = y.clone().into_data().try_to_vec().unwrap();
        let want: Vec<f32> = values.iter().zip(&masks).map(|(v, m)| v * m).collect();
        assert_eq!(got, want);
        let weights: Vec<f32> = (0..n).map(|i| (i % 5) as f32 - 2.0).collect();
        let w = Tensor::<1>::from_data(TensorData::new(weights.clone(), [n]), &device);
        let grads = (y * w).sum().backward();
        let g: Vec<f32> = x
            .grad(&grads)
            .expect("a gradient")
            .into_data()
            .try_to_vec()
            .unwrap();
        let want: Vec<f32> = weights.iter().zip(&masks).map(|(w, m)| w * m).collect();
        assert_eq!(g, want);
    }
}
