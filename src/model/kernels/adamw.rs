//! AdamW's update of one parameter as one operation of the backend: one pass over the
//! parameter, its gradient and its two moments. burn's `AdamW` takes some fifteen
//! element-wise operations a parameter, each a pass and an allocation of its own; a
//! training step of sd-default has about 150 parameters.

use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::Autodiff;
use burn::backend::flex::Flex;
use burn::backend::tensor::FloatTensor;
use burn::backend::{
    backend_extension, AutodiffBackend, Backend, Dispatch, ExtensionType, TensorMetadata,
};
use burn::tensor::{DType, Tensor};

use super::flex_host::{contiguous, f32s, tensor};

/// One step's constants: `time` is the step's number from 1 (the bias corrections').
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hyper {
    pub lr: f64,
    pub beta_1: f32,
    pub beta_2: f32,
    pub epsilon: f32,
    pub weight_decay: f32,
    pub time: i32,
}

impl Hyper {
    /// `(1 - lr λ, lr, 1 / (1 - β1^t), 1 / (1 - β2^t))`, as burn's `AdamW` rounds them.
    fn factors(&self) -> (f32, f32, f32, f32) {
        let decay = 1.0 - self.lr * self.weight_decay as f64;
        let c1 = 1.0 / (1f32 - self.beta_1.powi(self.time));
        let c2 = 1.0 / (1f32 - self.beta_2.powi(self.time));
        (decay as f32, self.lr as f32, c1, c2)
    }
}

/// A parameter after its step, with its moments.
#[derive(ExtensionType)]
pub struct Updated<B: Backend> {
    pub param: FloatTensor<B>,
    pub moment_1: FloatTensor<B>,
    pub moment_2: FloatTensor<B>,
}

/// The operation on each backend. The default body composes burn's own operations (it
/// serves backends without a kernel of their own); Flex has its kernel below.
#[backend_extension(Flex, Autodiff, Cube: cfg(feature = "cuda"))]
pub trait AdamWBackend: Backend {
    /// `m1 = β1 m1 + (1 - β1) g`, `m2 = β2 m2 + (1 - β2) g²`, and the parameter decayed
    /// and moved by `lr (m1 / (1 - β1^t)) / (sqrt(m2 / (1 - β2^t)) + ε)`.
    fn adamw_update(
        param: FloatTensor<Self>,
        grad: FloatTensor<Self>,
        moment_1: FloatTensor<Self>,
        moment_2: FloatTensor<Self>,
        hyper: Hyper,
    ) -> Updated<Self> {
        composite(param, grad, moment_1, moment_2, hyper)
    }
}

#[cfg(feature = "cuda")]
impl AdamWBackend for burn::backend::Cube {}

/// The update out of burn's own operations, in burn `AdamW`'s order.
fn composite<B: Backend>(
    param: FloatTensor<B>,
    grad: FloatTensor<B>,
    m1: FloatTensor<B>,
    m2: FloatTensor<B>,
    hyper: Hyper,
) -> Updated<B> {
    let (decay, lr, c1, c2) = hyper.factors();
    let (b1, b2) = (hyper.beta_1, hyper.beta_2);
    let m1 = B::float_add(
        B::float_mul_scalar(m1, b1.into()),
        B::float_mul_scalar(grad.clone(), (1.0 - b1).into()),
    );
    let squared = B::float_mul(grad.clone(), grad);
    let m2 = B::float_add(
        B::float_mul_scalar(m2, b2.into()),
        B::float_mul_scalar(squared, (1.0 - b2).into()),
    );
    let m1c = B::float_mul_scalar(m1.clone(), c1.into());
    let m2c = B::float_mul_scalar(m2.clone(), c2.into());
    let denom = B::float_add_scalar(B::float_sqrt(m2c), hyper.epsilon.into());
    let delta = B::float_mul_scalar(B::float_div(m1c, denom), lr.into());
    Updated {
        param: B::float_sub(B::float_mul_scalar(param, decay.into()), delta),
        moment_1: m1,
        moment_2: m2,
    }
}

/// `param`'s step with its gradient and moments (and the moments after it).
pub fn adamw_update<const D: usize>(
    param: Tensor<D>,
    grad: Tensor<D>,
    moment_1: Tensor<D>,
    moment_2: Tensor<D>,
    hyper: Hyper,
) -> (Tensor<D>, Tensor<D>, Tensor<D>) {
    let out = <Dispatch as AdamWBackend>::adamw_update(
        param.into_dispatch(),
        grad.into_dispatch(),
        moment_1.into_dispatch(),
        moment_2.into_dispatch(),
        hyper,
    );
    (
        Tensor::from_dispatch(out.param),
        Tensor::from_dispatch(out.moment_1),
        Tensor::from_dispatch(out.moment_2),
    )
}

/// The optimizer steps the inner (untracked) weights; on an autodiff tensor the update is
/// the inner backend's, not recorded.
impl<B: Backend + AdamWBackend, C: CheckpointStrategy> AdamWBackend for Autodiff<B, C> {
    fn adamw_update(
        param: FloatTensor<Self>,
        grad: FloatTensor<Self>,
        moment_1: FloatTensor<Self>,
        moment_2: FloatTensor<Self>,
        hyper: Hyper,
    ) -> Updated<Self> {
        let inner = |t: FloatTensor<Self>| Self::inner(t);
        let out = B::adamw_update(
            inner(param),
            inner(grad),
            inner(moment_1),
            inner(moment_2),
            hyper,
        );
        Updated {
            param: Self::from_inner(out.param),
            moment_1: Self::from_inner(out.moment_1),
            moment_2: Self::from_inner(out.moment_2),
        }
    }
}

impl AdamWBackend for Flex {
    fn adamw_update(
        param: FloatTensor<Self>,
        grad: FloatTensor<Self>,
        m1: FloatTensor<Self>,
        m2: FloatTensor<Self>,
        hyper: Hyper,
    ) -> Updated<Self> {
        let all = [&param, &grad, &m1, &m2];
        let shape = param.shape();
        let same = all
            .iter()
            .all(|t| t.dtype() == DType::F32 && t.shape() == shape);
        if !same {
            return composite(param, grad, m1, m2, hyper);
        }
        let (param, grad) = (contiguous(param), contiguous(grad));
        let (m1, m2) = (contiguous(m1), contiguous(m2));
        let (ps, gs, m1s, m2s) = (f32s(&param), f32s(&grad), f32s(&m1), f32s(&m2));
        let (decay, lr, c1, c2) = hyper.factors();
        let (b1, b2, eps) = (hyper.beta_1, hyper.beta_2, hyper.epsilon);
        let n = ps.len();
        let (mut p_out, mut m1_out, mut m2_out) = (vec![0f32; n], vec![0f32; n], vec![0f32; n]);
        let outs = p_out
            .iter_mut()
            .zip(m1_out.iter_mut().zip(m2_out.iter_mut()));
        let ins = ps.iter().zip(gs.iter().zip(m1s.iter().zip(m2s)));
        for ((p_o, (m1_o, m2_o)), (&p, (&g, (&m1, &m2)))) in outs.zip(ins) {
            let m1 = m1 * b1 + g * (1.0 - b1);
            let m2 = m2 * b2 + g * g * (1.0 - b2);
            *m1_o = m1;
            *m2_o = m2;
            *p_o = p * decay - (m1 * c1) / ((m2 * c2).sqrt() + eps) * lr;
        }
        Updated {
            param: tensor(p_out, shape.clone()),
            moment_1: tensor(m1_out, shape.clone()),
            moment_2: tensor(m2_out, shape),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::kernels::flex_host::{gap, uniform};
    use crate::rng::SplitMix;

    /// The kernel is the composite, over several steps.
    #[test]
    fn the_kernel_is_the_composite() {
        let mut rng = SplitMix(8);
        let dims = [37, 19];
        let mut p = uniform(&mut rng, &dims, -1.0, 1.0);
        let (mut m1, mut m2) = (
            uniform(&mut rng, &dims, -0.1, 0.1),
            uniform(&mut rng, &dims, 0.0, 0.01),
        );
        for time in 1..4 {
            let g = uniform(&mut rng, &dims, -2.0, 2.0);
            let hyper = Hyper {
                lr: 1e-3,
                beta_1: 0.9,
                beta_2: 0.999,
                epsilon: 1e-5,
                weight_decay: 1e-2,
                time,
            };
            let ours = Flex::adamw_update(p.clone(), g.clone(), m1.clone(), m2.clone(), hyper);
            let theirs = composite::<Flex>(p, g, m1, m2, hyper);
            assert!(gap(theirs.param, ours.param.clone()) < 1e-6, "param");
            assert!(gap(theirs.moment_1, ours.moment_1.clone()) < 1e-6, "m1");
            assert!(gap(theirs.moment_2, ours.moment_2.clone()) < 1e-6, "m2");
            (p, m1, m2) = (ours.param, ours.moment_1, ours.moment_2);
        }
    }
}
