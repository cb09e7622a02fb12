//! Softmax over the last axis as one operation of the backend with its own backward pass:
//! the attention weights of every transformer layer in training.
//!
//! burn's autodiff has no softmax of its own: it records burn's composite (a detached
//! maximum, a subtraction, an exponential, a sum and a division), each an element-wise
//! pass over the scores with an allocation, and the division's gradient alone takes
//! several more. Here the forward pass is burn-flex's own fused softmax (one sweep of each
//! row) and the backward pass one more, `dx = y (g - Σ g y)` from the output it kept, rows
//! shared out over rayon's threads.

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::autodiff::Autodiff;
use burn::backend::flex::{Flex, FlexTensor};
use burn::backend::tensor::FloatTensor;
use burn::backend::{backend_extension, Backend, Dispatch, TensorMetadata};
use burn::tensor::{DType, Tensor};
use rayon::prelude::*;

use super::flex_host::{contiguous, f32s, tensor};

/// Elements per rayon task: a task of some 256 KB.
const ELEMENTS_PER_TASK: usize = 1 << 16;

/// The operation on each backend. The default bodies compose burn's own operations (they
/// serve backends without a kernel of their own); Flex has its backward kernel below.
#[backend_extension(Flex, Autodiff, Cube: cfg(feature = "cuda"))]
pub trait SoftmaxBackend: Backend {
    /// `exp(x - max) / Σ exp(x - max)` over the last axis.
    fn softmax_last(x: FloatTensor<Self>) -> FloatTensor<Self> {
        let last = x.shape().num_dims() - 1;
        Self::softmax(x, last)
    }

    /// The gradient of [`softmax_last`](SoftmaxBackend::softmax_last) with respect to its
    /// input, given its output `y` and the gradient `g` of that: `y (g - Σ g y)`.
    fn softmax_last_backward(y: FloatTensor<Self>, g: FloatTensor<Self>) -> FloatTensor<Self> {
        composite_backward::<Self>(y, g)
    }
}

/// The gradient out of burn's own operations.
fn composite_backward<B: Backend>(y: FloatTensor<B>, g: FloatTensor<B>) -> FloatTensor<B> {
    let last = y.shape().num_dims().saturating_sub(1);
    let dot = B::float_sum_dim(B::float_mul(g.clone(), y.clone()), last);
    B::float_mul(y, B::float_sub(g, dot))
}

#[cfg(feature = "cuda")]
impl SoftmaxBackend for burn::backend::Cube {}

/// Softmax over the last axis of `x`. In training (an autodiff device) through this
/// operation, else burn's `softmax` (the unit tests below hold the two equal).
pub fn softmax<const D: usize>(x: Tensor<D>) -> Tensor<D> {
    if !x.device().is_autodiff() {
        return burn::tensor::activation::softmax(x, D - 1);
    }
    Tensor::from_dispatch(<Dispatch as SoftmaxBackend>::softmax_last(
        x.into_dispatch(),
    ))
}

#[derive(Debug)]
struct SoftmaxLast;

impl<B: Backend + SoftmaxBackend> Backward<B, 1> for SoftmaxLast {
    /// The output.
    type State = FloatTensor<B>;

    fn backward(self, ops: Ops<Self::State, 1>, grads: &mut Gradients, _: &mut Checkpointer) {
        let [node_x] = ops.parents;
        let grad = grads.consume::<B>(&ops.node);
        if let Some(node) = node_x {
            grads.register::<B>(node.id, B::softmax_last_backward(ops.state, grad));
        }
    }
}

impl<B: Backend + SoftmaxBackend, C: CheckpointStrategy> SoftmaxBackend for Autodiff<B, C> {
    fn softmax_last(x: FloatTensor<Self>) -> FloatTensor<Self> {
        let prep = SoftmaxLast
            .prepare::<C>([x.node()])
            .compute_bound()
            .stateful();
        match prep {
            OpsKind::Tracked(prep) => {
                let y = B::softmax_last(x.into_primitive());
                prep.finish(y.clone(), y)
            }
            OpsKind::UnTracked(prep) => prep.finish(B::softmax_last(x.into_primitive())),
        }
    }

    fn softmax_last_backward(_y: FloatTensor<Self>, _g: FloatTensor<Self>) -> FloatTensor<Self> {
        unreachable!("the softmax's backward pass is not differentiated twice")
    }
}

/// The last axis's size, where the kernels apply (`f32`, rows of at least one element).
fn rows_of(x: &FlexTensor) -> Option<usize> {
    let shape = x.shape();
    let width = *shape.last()?;
    (x.dtype() == DType::F32 && width > 0).then_some(width)
}

/// Whole rows of `width` per rayon task.
fn task_len(width: usize) -> usize {
    (ELEMENTS_PER_TASK / width).max(1) * width
}

/// The forward pass is the trait's default: burn-flex's own fused softmax (a sweep of each
/// row, rows over rayon's threads).
impl SoftmaxBackend for Flex {
    fn softmax_last_backward(y: FloatTensor<Self>, g: FloatTensor<Self>) -> FloatTensor<Self> {
        let Some(width) = rows_of(&y) else {
            return composite_backward::<Flex>(y, g);
        };
        let shape = y.shape();
        let (y, g) = (contiguous(y), contiguous(g));
        let (ys, gs) = (f32s(&y), f32s(&g));
        let mut dx = vec![0f32; ys.len()];
        let task = task_len(width);
        dx.par_chunks_mut(task)
            .zip(ys.par_chunks(task).zip(gs.par_chunks(task)))
            .for_each(|(dx, (y, g))| {
                let rows = dx.chunks_exact_mut(width).zip(y.chunks_exact(width));
                for ((dx, y), g) in rows.zip(g.chunks_exact(width)) {
                    let dot: f32 = y.iter().zip(g).map(|(y, g)| y * g).sum();
                    for ((dx, &y), &g) in dx.iter_mut().zip(y).zip(g) {
                        *dx = y * (g - dot);
                    }
                }
            });
        tensor(dx, shape)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::kernels::conv::tests::gap;
    use burn::tensor::{Device, Distribution};

    /// The operation against burn's softmax on an autodiff device: output and the input's
    /// gradient, over more rows than one task takes and rows of very different ranges.
    #[test]
    fn equals_burns_softmax() {
        let device = Device::flex().autodiff();
        device.seed(4);
        let base = Tensor::<4>::random([2, 3, 700, 37], Distribution::Normal(0.0, 3.0), &device);
        let range = Tensor::<4>::random([2, 3, 700, 1], Distribution::Uniform(0.1, 10.0), &device);
        let input = (base * range).detach();
        let weights = Tensor::<4>::random([2, 3, 700, 37], Distribution::Default, &device);

        let x = input.clone().require_grad();
        let ours = softmax(x.clone());
        let xr = input.require_grad();
        let theirs = burn::tensor::activation::softmax(xr.clone(), 3);
        assert!(gap(theirs.clone(), ours.clone()) < 1e-6, "output");
        let g_ours = (ours * weights.clone()).sum().backward();
        let g_theirs = (theirs * weights).sum().backward();
        let (a, b) = (xr.grad(&g_theirs), x.grad(&g_ours));
        let (a, b) = (a.expect("a gradient"), b.expect("a gradient"));
        assert!(gap(a, b) < 1e-5, "input gradient");
    }

    /// The composite gradient the other backends take is the Flex kernel's.
    #[test]
    fn the_composite_gradient_is_the_kernel() {
        use crate::model::kernels::flex_host::{self, uniform};
        let mut rng = crate::rng::SplitMix(5);
        let x = uniform(&mut rng, &[3, 300, 29], -3.0, 3.0);
        let g = uniform(&mut rng, &[3, 300, 29], -3.0, 3.0);
        let y = Flex::softmax_last(x);
        let ours = Flex::softmax_last_backward(y.clone(), g.clone());
        let gap = flex_host::gap(composite_backward::<Flex>(y, g), ours);
        assert!(gap < 1e-6, "{gap} of the scale");
    }
}
