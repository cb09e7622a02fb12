//! A linear layer over rows, `x W + b`, as one operation of the backend with its own
//! backward pass: every projection and feed-forward of the transformers. Through burn's
//! operations each product's output was allocated twice over (burn-flex's `empty` zeroes a
//! byte vector, then copies it into aligned storage: 6% of a training step), the bias was
//! added in a pass of its own and its gradient summed in another. Here the output starts
//! as the bias's rows and the product adds to it; the backward pass reads `W` and `x`
//! transposed by their strides, and the bias's gradient is the column sums of `G`. A layer
//! without a bias stays burn's.

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::autodiff::Autodiff;
use burn::backend::flex::{Flex, FlexTensor};
use burn::backend::tensor::FloatTensor;
use burn::backend::{backend_extension, Backend, Dispatch, ExtensionType, TensorMetadata};
use burn::tensor::{DType, Shape, Tensor};

use super::flex_host::{contiguous, f32s, tensor};
use super::product::threaded_product;

/// The gradients of a linear layer's weight `[I, O]` and bias `[O]`.
#[derive(ExtensionType)]
pub struct ParameterGradients<B: Backend> {
    pub weight: FloatTensor<B>,
    pub bias: FloatTensor<B>,
}

/// The operation on each backend. The default bodies compose burn's own operations (they
/// serve backends without a kernel of their own); Flex has its kernels below.
#[backend_extension(Flex, Autodiff, Cube: cfg(feature = "cuda"))]
pub trait LinearBackend: Backend {
    /// `x [R, I] weight [I, O] + bias [O]`: `[R, O]`.
    fn linear_rows(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
    ) -> FloatTensor<Self> {
        composite::<Self>(x, weight, bias)
    }

    /// The gradient of [`linear_rows`](LinearBackend::linear_rows) with respect to `x`,
    /// given the output's gradient `grad [R, O]`: `grad weightᵀ`.
    fn linear_rows_input_grad(
        grad: FloatTensor<Self>,
        weight: FloatTensor<Self>,
    ) -> FloatTensor<Self> {
        input_grad::<Self>(grad, weight)
    }

    /// The gradients of the weight (`xᵀ grad`) and the bias (`grad`'s column sums).
    fn linear_rows_parameter_grads(
        x: FloatTensor<Self>,
        grad: FloatTensor<Self>,
    ) -> ParameterGradients<Self> {
        parameter_grads::<Self>(x, grad)
    }
}

#[cfg(feature = "cuda")]
impl LinearBackend for burn::backend::Cube {}

/// The layer out of burn's own operations.
fn composite<B: Backend>(
    x: FloatTensor<B>,
    weight: FloatTensor<B>,
    bias: FloatTensor<B>,
) -> FloatTensor<B> {
    let outputs = bias.shape()[0];
    let bias = B::float_reshape(bias, Shape::new([1, outputs]));
    B::float_add(B::float_matmul(x, weight), bias)
}

/// The input's gradient out of burn's own operations.
fn input_grad<B: Backend>(grad: FloatTensor<B>, weight: FloatTensor<B>) -> FloatTensor<B> {
    B::float_matmul(grad, B::float_transpose(weight))
}

/// The weight's and the bias's gradients out of burn's own operations.
fn parameter_grads<B: Backend>(x: FloatTensor<B>, grad: FloatTensor<B>) -> ParameterGradients<B> {
    let outputs = grad.shape()[1];
    let bias = B::float_sum_dim(grad.clone(), 0);
    ParameterGradients {
        weight: B::float_matmul(B::float_transpose(x), grad),
        bias: B::float_reshape(bias, Shape::new([outputs])),
    }
}

/// `x [R, I] weight [I, O] + bias [O]`, through this operation on every device.
pub fn linear_rows(x: Tensor<2>, weight: Tensor<2>, bias: Tensor<1>) -> Tensor<2> {
    Tensor::from_dispatch(<Dispatch as LinearBackend>::linear_rows(
        x.into_dispatch(),
        weight.into_dispatch(),
        bias.into_dispatch(),
    ))
}

#[derive(Debug)]
struct LinearRows;

impl<B: Backend + LinearBackend> Backward<B, 3> for LinearRows {
    /// The input and the weight.
    type State = (FloatTensor<B>, FloatTensor<B>);

    fn backward(self, ops: Ops<Self::State, 3>, grads: &mut Gradients, _: &mut Checkpointer) {
        let [node_x, node_w, node_b] = ops.parents;
        let grad = grads.consume::<B>(&ops.node);
        let (x, weight) = ops.state;
        if node_w.is_some() || node_b.is_some() {
            let g = B::linear_rows_parameter_grads(x, grad.clone());
            for (node, value) in [(node_w, g.weight), (node_b, g.bias)] {
                if let Some(node) = node {
                    grads.register::<B>(node.id, value);
                }
            }
        }
        if let Some(node) = node_x {
            grads.register::<B>(node.id, B::linear_rows_input_grad(grad, weight));
        }
    }
}

impl<B: Backend + LinearBackend, C: CheckpointStrategy> LinearBackend for Autodiff<B, C> {
    fn linear_rows(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
    ) -> FloatTensor<Self> {
        let prep = LinearRows
            .prepare::<C>([x.node(), weight.node(), bias.node()])
            .compute_bound()
            .stateful();
        let (xp, wp, bp) = (
            x.primitive().clone(),
            weight.primitive().clone(),
            bias.primitive().clone(),
        );
        match prep {
            OpsKind::Tracked(prep) => {
                let y = B::linear_rows(xp.clone(), wp.clone(), bp);
                prep.finish((xp, wp), y)
            }
            OpsKind::UnTracked(prep) => prep.finish(B::linear_rows(xp, wp, bp)),
        }
    }

    fn linear_rows_input_grad(
        _grad: FloatTensor<Self>,
        _weight: FloatTensor<Self>,
    ) -> FloatTensor<Self> {
        unreachable!("the linear layer's backward pass is not differentiated twice")
    }

    fn linear_rows_parameter_grads(
        _x: FloatTensor<Self>,
        _grad: FloatTensor<Self>,
    ) -> ParameterGradients<Self> {
        unreachable!("the linear layer's backward pass is not differentiated twice")
    }
}

/// The sizes of two `f32` matrices, where both are.
fn matrices(a: &FlexTensor, b: &FlexTensor) -> Option<([usize; 2], [usize; 2])> {
    let f32s = a.dtype() == DType::F32 && b.dtype() == DType::F32;
    let (sa, sb) = (a.shape(), b.shape());
    (f32s && sa.num_dims() == 2 && sb.num_dims() == 2).then(|| ([sa[0], sa[1]], [sb[0], sb[1]]))
}

impl LinearBackend for Flex {
    fn linear_rows(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
    ) -> FloatTensor<Self> {
        let bias_fits = bias.dtype() == DType::F32 && bias.shape().num_dims() == 1;
        let Some(([r, i], [_, o])) = matrices(&x, &weight)
            .filter(|([_, i], [wi, o])| i == wi && bias_fits && bias.shape()[0] == *o)
        else {
            return composite::<Self>(x, weight, bias);
        };
        let (x, weight, bias) = (contiguous(x), contiguous(weight), contiguous(bias));
        // The bias's rows, which the product adds to.
        let mut out = f32s(&bias).repeat(r);
        let operands = (f32s(&x), (i, 1), f32s(&weight), (o, 1));
        threaded_product((r, o, i), (&mut out, o), true, operands);
        tensor(out, Shape::new([r, o]))
    }

    fn linear_rows_input_grad(
        grad: FloatTensor<Self>,
        weight: FloatTensor<Self>,
    ) -> FloatTensor<Self> {
        let Some(([r, o], [i, _])) = matrices(&grad, &weight).filter(|([_, o], [_, wo])| o == wo)
        else {
            return input_grad::<Self>(grad, weight);
        };
        let (grad, weight) = (contiguous(grad), contiguous(weight));
        let mut dx = vec![0f32; r * i];
        // Wᵀ [O, I] read in place: element (p, j) is W's (j, p).
        let operands = (f32s(&grad), (o, 1), f32s(&weight), (1, o));
        threaded_product((r, i, o), (&mut dx, i), false, operands);
        tensor(dx, Shape::new([r, i]))
    }

    fn linear_rows_parameter_grads(
        x: FloatTensor<Self>,
        grad: FloatTensor<Self>,
    ) -> ParameterGradients<Self> {
        let Some(([r, i], [_, o])) = matrices(&x, &grad).filter(|([r, _], [gr, _])| r == gr) else {
            return parameter_grads::<Self>(x, grad);
        };
        let (x, grad) = (contiguous(x), contiguous(grad));
        let g = f32s(&grad);
        let mut dw = vec![0f32; i * o];
        // Xᵀ [I, R] read in place: element (a, c) is X's (c, a).
        threaded_product(
            (i, o, r),
            (&mut dw, o),
            false,
            (f32s(&x), (1, i), g, (o, 1)),
        );
        let mut db = vec![0f32; o];
        for row in g.chunks_exact(o.max(1)) {
            db.iter_mut().zip(row).for_each(|(s, v)| *s += v);
        }
        ParameterGradients {
            weight: tensor(dw, Shape::new([i, o])),
            bias: tensor(db, Shape::new([o])),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::kernels::conv::tests::gap;
    use crate::rng::SplitMix;
    use burn::tensor::{Device, TensorData};

    /// The operation against burn's `x W + b` on an autodiff device: the output and the
    /// gradients of the input, the weight and the bias; and with the input untracked.
    #[test]
    fn equals_burns_linear() {
        // Drawn on the host: the device's generator is shared with the tests beside this one.
        let device = Device::flex().autodiff();
        let mut rng = SplitMix(11);
        let mut rand = |s: Vec<usize>| {
            let v: Vec<f32> = (0..s.iter().product())
                .map(|_| rng.uniform(-2.0, 2.0) as f32)
                .collect();
            Tensor::<2>::from_data(TensorData::new(v, s), &device)
        };
        let (r, i, o) = (203, 37, 29);
        let (x0, w0, g) = (rand(vec![r, i]), rand(vec![i, o]), rand(vec![r, o]));
        let b0: Tensor<1> = rand(vec![1, o]).reshape([o]);
        let leaf2 = |t: &Tensor<2>| t.clone().detach().require_grad();
        for input_tracked in [true, false] {
            let x_of = |t: &Tensor<2>| match input_tracked {
                true => leaf2(t),
                false => t.clone().detach(),
            };
            let (x, w, b) = (x_of(&x0), leaf2(&w0), b0.clone().detach().require_grad());
            let ours = linear_rows(x.clone(), w.clone(), b.clone());
            let (xr, wr, br) = (x_of(&x0), leaf2(&w0), b0.clone().detach().require_grad());
            let theirs = xr.clone().matmul(wr.clone()) + br.clone().unsqueeze_dim(0);
            assert!(gap(theirs.clone(), ours.clone()) < 1e-6, "output");
            let g_ours = (ours * g.clone()).sum().backward();
            let g_theirs = (theirs * g.clone()).sum().backward();
            assert_eq!(x.grad(&g_ours).is_some(), input_tracked);
            let mut pairs = vec![(&w, &wr, "weight")];
            if input_tracked {
                pairs.push((&x, &xr, "x"));
            }
            for (ours, theirs, what) in pairs {
                let want = theirs.grad(&g_theirs).expect("a gradient");
                let got = ours.grad(&g_ours).expect("a gradient");
                assert!(gap(want, got) < 1e-5, "{what} gradient");
            }
            let want = br.grad(&g_theirs).expect("a gradient");
            let got = b.grad(&g_ours).expect("a gradient");
            assert!(gap(want, got) < 1e-5, "bias gradient");
        }
    }

    /// The composite backward the other backends take is the Flex kernels'.
    #[test]
    fn the_composite_is_the_kernel() {
        use crate::model::kernels::flex_host::{self, uniform};
        let mut rng = SplitMix(12);
        let x = uniform(&mut rng, &[57, 13], -2.0, 2.0);
        let w = uniform(&mut rng, &[13, 6], -2.0, 2.0);
        let b = uniform(&mut rng, &[6], -2.0, 2.0);
        let g = uniform(&mut rng, &[57, 6], -2.0, 2.0);
        let ours = Flex::linear_rows(x.clone(), w.clone(), b.clone());
        let theirs = composite::<Flex>(x.clone(), w.clone(), b);
        assert!(flex_host::gap(theirs, ours) < 1e-6, "output");
        let dx = Flex::linear_rows_input_grad(g.clone(), w.clone());
        let want = input_grad::<Flex>(g.clone(), w);
        assert!(flex_host::gap(want, dx) < 1e-6, "input gradient");
        let ours = Flex::linear_rows_parameter_grads(x.clone(), g.clone());
        let want = parameter_grads::<Flex>(x, g);
        assert!(
            flex_host::gap(want.weight, ours.weight) < 1e-6,
            "weight gradient"
        );
        assert!(flex_host::gap(want.bias, ours.bias) < 1e-6, "bias gradient");
    }
}
