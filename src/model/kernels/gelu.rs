//! GELU (the exact one, `x Φ(x)`) as one operation of the backend with its own backward
//! pass: the feed-forward of every transformer layer. burn-flex's own is one pass each way
//! too, but calls libm's `erff` an element; here `erf` and `exp` are branch-free
//! polynomials (`vector_math`) and each pass runs in vector code.

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::autodiff::Autodiff;
use burn::backend::flex::{Flex, FlexTensor};
use burn::backend::ops::ActivationOps;
use burn::backend::tensor::FloatTensor;
use burn::backend::{backend_extension, Backend, Dispatch, TensorMetadata};
use burn::tensor::{DType, Tensor};
use rayon::prelude::*;

use super::flex_host::{contiguous, f32s, tensor};
use super::vector_math::{erf, exp, zip_map};

/// Elements per rayon task: a task of some 256 KB.
const ELEMENTS_PER_TASK: usize = 1 << 16;

/// The operation on each backend. The default bodies are the backend's own GELU and its
/// gradient; Flex has its kernels below.
#[backend_extension(Flex, Autodiff, Cube: cfg(feature = "cuda"))]
pub trait GeluBackend: Backend {
    /// `x Φ(x) = x (1 + erf(x / √2)) / 2`.
    fn gelu_exact(x: FloatTensor<Self>) -> FloatTensor<Self> {
        Self::gelu(x)
    }

    /// The gradient of [`gelu_exact`](GeluBackend::gelu_exact) at `x`, times `g`:
    /// `g (Φ(x) + x φ(x))`.
    fn gelu_exact_backward(x: FloatTensor<Self>, g: FloatTensor<Self>) -> FloatTensor<Self> {
        Self::gelu_backward(x, g)
    }
}

#[cfg(feature = "cuda")]
impl GeluBackend for burn::backend::Cube {}

/// GELU of `x`, through this operation on every device (the unit tests hold it equal to
/// burn's).
pub fn gelu<const D: usize>(x: Tensor<D>) -> Tensor<D> {
    Tensor::from_dispatch(<Dispatch as GeluBackend>::gelu_exact(x.into_dispatch()))
}

#[derive(Debug)]
struct GeluExact;

impl<B: Backend + GeluBackend> Backward<B, 1> for GeluExact {
    /// The input.
    type State = FloatTensor<B>;

    fn backward(self, ops: Ops<Self::State, 1>, grads: &mut Gradients, _: &mut Checkpointer) {
        let [node_x] = ops.parents;
        let grad = grads.consume::<B>(&ops.node);
        if let Some(node) = node_x {
            grads.register::<B>(node.id, B::gelu_exact_backward(ops.state, grad));
        }
    }
}

impl<B: Backend + GeluBackend, C: CheckpointStrategy> GeluBackend for Autodiff<B, C> {
    fn gelu_exact(x: FloatTensor<Self>) -> FloatTensor<Self> {
        let prep = GeluExact
            .prepare::<C>([x.node()])
            .compute_bound()
            .stateful();
        match prep {
            OpsKind::Tracked(prep) => {
                let input = x.primitive().clone();
                let y = B::gelu_exact(input.clone());
                prep.finish(input, y)
            }
            OpsKind::UnTracked(prep) => prep.finish(B::gelu_exact(x.into_primitive())),
        }
    }

    fn gelu_exact_backward(_x: FloatTensor<Self>, _g: FloatTensor<Self>) -> FloatTensor<Self> {
        unreachable!("GELU's backward pass is not differentiated twice")
    }
}

const FRAC_1_SQRT_2: f32 = std::f32::consts::FRAC_1_SQRT_2;
/// `1 / √(2π)`.
const FRAC_1_SQRT_2PI: f32 = 0.398_942_3;

/// `f(x, g)` over the elements of `x` and `g` (the same shape), tasks over rayon's threads.
fn elementwise(
    x: FlexTensor,
    g: Option<FlexTensor>,
    f: impl Fn(f32, f32) -> f32 + Copy + Sync,
) -> FlexTensor {
    let shape = x.shape();
    let x = contiguous(x);
    let g = g.map(contiguous);
    let xs = f32s(&x);
    let gs = g.as_ref().map_or(xs, f32s);
    let mut out = vec![0f32; xs.len()];
    out.par_chunks_mut(ELEMENTS_PER_TASK)
        .zip(
            xs.par_chunks(ELEMENTS_PER_TASK)
                .zip(gs.par_chunks(ELEMENTS_PER_TASK)),
        )
        .for_each(|(out, (x, g))| zip_map(x, g, out, f));
    tensor(out, shape)
}

impl GeluBackend for Flex {
    fn gelu_exact(x: FloatTensor<Self>) -> FloatTensor<Self> {
        if x.dtype() != DType::F32 {
            return Self::gelu(x);
        }
        elementwise(x, None, |x, _| 0.5 * x * (1.0 + erf(x * FRAC_1_SQRT_2)))
    }

    fn gelu_exact_backward(x: FloatTensor<Self>, g: FloatTensor<Self>) -> FloatTensor<Self> {
        if x.dtype() != DType::F32 || g.dtype() != DType::F32 || x.shape() != g.shape() {
            return Self::gelu_backward(x, g);
        }
        elementwise(x, Some(g), |x, g| {
            let cdf = 0.5 * (1.0 + erf(x * FRAC_1_SQRT_2));
            let pdf = FRAC_1_SQRT_2PI * exp(-0.5 * x * x);
            g * (cdf + x * pdf)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::kernels::conv::tests::gap;
    use burn::tensor::Device;

    /// The operation against burn's GELU on an autodiff device: output and gradient, over
    /// more elements than one task takes.
    #[test]
    fn equals_burns_gelu() {
        // Drawn on the host: the device's generator is shared with the tests beside this one.
        let device = Device::flex().autodiff();
        let mut rng = crate::rng::SplitMix(10);
        let mut rand = |lo: f64, hi: f64| {
            let v: Vec<f32> = (0..3 * 300 * 97)
                .map(|_| rng.uniform(lo, hi) as f32)
                .collect();
            Tensor::<3>::from_data(burn::tensor::TensorData::new(v, [3, 300, 97]), &device)
        };
        let (input, weights) = (rand(-8.0, 8.0), rand(0.0, 1.0));
        let x = input.clone().require_grad();
        let ours = gelu(x.clone());
        let xr = input.require_grad();
        let theirs = burn::tensor::activation::gelu(xr.clone());
        assert!(gap(theirs.clone(), ours.clone()) < 1e-6, "output");
        let g_ours = (ours * weights.clone()).sum().backward();
        let g_theirs = (theirs * weights).sum().backward();
        let (a, b) = (xr.grad(&g_theirs), x.grad(&g_ours));
        let (a, b) = (a.expect("a gradient"), b.expect("a gradient"));
        assert!(gap(a, b) < 1e-6, "input gradient");
    }
}
