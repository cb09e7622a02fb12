//! Batch normalisation with the batch's own statistics, and the ReLU after it, as one
//! operation of the backend with its own backward pass: the training path of ResNet-18.
//!
//! burn computes a training batch norm out of tensor operations (a transposed copy and a
//! mean for each statistic, then six element-wise passes; twice that backwards), and
//! burn-flex runs each of them on one core. With ten 224 px frames per window, the
//! ResNet's batch norms see 1.6 GB of activations per step, so those passes were a large
//! share of an image training step. Here each direction is two passes over the
//! activation (the statistics, then the output), spread over rayon's threads, and the
//! ReLU's mask is recomputed from the input rather than kept.

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::autodiff::Autodiff;
use burn::backend::flex::{Flex, FlexTensor};
use burn::backend::tensor::FloatTensor;
use burn::backend::{
    backend_extension, AutodiffBackend, Backend, Dispatch, ExtensionType, TensorMetadata,
};
use burn::nn::BatchNorm;
use burn::tensor::{DType, Shape, Tensor};
use rayon::prelude::*;

use super::flex_host::{contiguous, f32s, tensor, written_by_planes};

/// What the forward pass hands out: the output and the batch's per-channel mean and
/// (biased) variance, which feed the running statistics.
#[derive(ExtensionType)]
pub struct Normalized<B: Backend> {
    pub output: FloatTensor<B>,
    pub mean: FloatTensor<B>,
    pub variance: FloatTensor<B>,
}

/// The gradients of [`Normalized::output`] with respect to the input, gamma and beta.
#[derive(ExtensionType)]
pub struct NormGradients<B: Backend> {
    pub x: FloatTensor<B>,
    pub gamma: FloatTensor<B>,
    pub beta: FloatTensor<B>,
}

/// What the backward pass takes of the forward pass: its inputs, options and the batch's
/// statistics.
#[derive(ExtensionType)]
pub struct Forwarded<B: Backend> {
    pub x: FloatTensor<B>,
    pub gamma: FloatTensor<B>,
    pub beta: FloatTensor<B>,
    pub mean: FloatTensor<B>,
    pub variance: FloatTensor<B>,
    pub epsilon: f64,
    pub relu: bool,
}

/// The operation on each backend. The default bodies compose burn's own operations (they
/// serve backends without a kernel of their own); Flex has its kernels below.
#[backend_extension(Flex, Autodiff, Cube: cfg(feature = "cuda"))]
pub trait BatchNormBackend: Backend {
    /// `relu?(gamma * (x - mean) / sqrt(var + epsilon) + beta)` over `[N, C, ...]`, with
    /// the mean and variance of each channel over the batch and the spatial positions.
    fn batch_norm_relu(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        epsilon: f64,
        relu: bool,
    ) -> Normalized<Self> {
        composite(x, gamma, beta, epsilon, relu)
    }

    /// The gradients of [`batch_norm_relu`](BatchNormBackend::batch_norm_relu), given what
    /// its forward pass saw and returned and the gradient of its output.
    fn batch_norm_relu_backward(
        #[extension_type] forward: Forwarded<Self>,
        grad: FloatTensor<Self>,
    ) -> NormGradients<Self> {
        composite_backward(forward, grad)
    }
}

/// The operation out of burn's own: its training batch norm, then the ReLU.
fn composite<B: Backend>(
    x: FloatTensor<B>,
    gamma: FloatTensor<B>,
    beta: FloatTensor<B>,
    epsilon: f64,
    relu: bool,
) -> Normalized<B> {
    let stats = B::batch_norm_train(x, gamma, beta, epsilon);
    let output = match relu {
        true => B::relu(stats.output),
        false => stats.output,
    };
    Normalized {
        output,
        mean: stats.mean,
        variance: stats.variance,
    }
}

/// The gradients out of burn's own operations: the ReLU's mask from the recomputed output,
/// then burn's batch norm backward pass.
fn composite_backward<B: Backend>(f: Forwarded<B>, grad: FloatTensor<B>) -> NormGradients<B> {
    let grad = match f.relu {
        true => {
            let output = B::batch_norm(
                f.x.clone(),
                f.gamma.clone(),
                f.beta,
                f.mean.clone(),
                f.variance.clone(),
                f.epsilon,
            );
            B::relu_backward(B::relu(output), grad)
        }
        false => grad,
    };
    let g = B::batch_norm_train_backward(f.x, f.gamma, f.mean, f.variance, f.epsilon, grad);
    NormGradients {
        x: g.x_grad,
        gamma: g.gamma_grad,
        beta: g.beta_grad,
    }
}

#[cfg(feature = "cuda")]
impl BatchNormBackend for burn::backend::Cube {}

/// `bn`'s training forward pass followed by a ReLU when `relu`, updating its running
/// statistics as burn's `BatchNorm::forward` does. Off the training path (no autodiff, or a
/// frozen layer) it is `bn.forward` and the ReLU (the unit tests below hold the two equal).
pub fn batch_norm<const D: usize>(bn: &BatchNorm, x: Tensor<D>, relu: bool) -> Tensor<D> {
    let training = x.device().is_autodiff() && bn.training.is_enabled();
    if !training {
        let y = bn.forward(x);
        return match relu {
            true => burn::tensor::activation::relu(y),
            false => y,
        };
    }
    fused(bn, x, relu)
}

/// The training path of [`batch_norm`], through the fused operation.
fn fused<const D: usize>(bn: &BatchNorm, x: Tensor<D>, relu: bool) -> Tensor<D> {
    let device = x.device();
    let out = <Dispatch as BatchNormBackend>::batch_norm_relu(
        x.into_dispatch(),
        bn.gamma.val().into_dispatch(),
        bn.beta.val().into_dispatch(),
        bn.epsilon,
        relu,
    );
    let mean: Tensor<1> = Tensor::from_dispatch(out.mean);
    let variance: Tensor<1> = Tensor::from_dispatch(out.variance);
    let m = bn.momentum;
    let running = |state: &burn::module::RunningState<Tensor<1>>, batch: Tensor<1>| {
        let old = state.value_sync().to_device(&device);
        state.update(
            old.mul_scalar(1.0 - m)
                .add(batch.detach().mul_scalar(m))
                .detach(),
        );
    };
    running(&bn.running_mean, mean);
    running(&bn.running_var, variance);
    Tensor::from_dispatch(out.output)
}

#[derive(Debug)]
struct BatchNormRelu;

/// What the backward pass keeps: gamma, beta, the batch's statistics, epsilon and whether
/// a ReLU followed (the input comes back through the checkpointer).
type Saved<B> = (
    burn::backend::autodiff::NodeId,
    FloatTensor<B>,
    FloatTensor<B>,
    FloatTensor<B>,
    FloatTensor<B>,
    f64,
    bool,
);

impl<B: Backend + BatchNormBackend> Backward<B, 3> for BatchNormRelu {
    type State = Saved<B>;

    fn backward(self, ops: Ops<Self::State, 3>, grads: &mut Gradients, ckpt: &mut Checkpointer) {
        let [node_x, node_gamma, node_beta] = ops.parents;
        let grad = grads.consume::<B>(&ops.node);
        let (x, gamma, beta, mean, variance, epsilon, relu) = ops.state;
        let x = ckpt.retrieve_node_output::<FloatTensor<B>>(x);
        let forward = Forwarded {
            x,
            gamma,
            beta,
            mean,
            variance,
            epsilon,
            relu,
        };
        let g = B::batch_norm_relu_backward(forward, grad);
        for (node, value) in [(node_x, g.x), (node_gamma, g.gamma), (node_beta, g.beta)] {
            if let Some(node) = node {
                grads.register::<B>(node.id, value);
            }
        }
    }
}

impl<B: Backend + BatchNormBackend, C: CheckpointStrategy> BatchNormBackend for Autodiff<B, C> {
    fn batch_norm_relu(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        epsilon: f64,
        relu: bool,
    ) -> Normalized<Self> {
        let prep = BatchNormRelu
            .prepare::<C>([x.node(), gamma.node(), beta.node()])
            .compute_bound()
            .stateful();
        let (gamma_p, beta_p) = (gamma.primitive().clone(), beta.primitive().clone());
        let (output, mean, variance) = match prep {
            OpsKind::Tracked(mut prep) => {
                let x_id = prep.checkpoint(&x);
                let out = B::batch_norm_relu(
                    x.into_primitive(),
                    gamma_p.clone(),
                    beta_p.clone(),
                    epsilon,
                    relu,
                );
                let state = (
                    x_id,
                    gamma_p,
                    beta_p,
                    out.mean.clone(),
                    out.variance.clone(),
                    epsilon,
                    relu,
                );
                (prep.finish(state, out.output), out.mean, out.variance)
            }
            OpsKind::UnTracked(prep) => {
                let out = B::batch_norm_relu(x.into_primitive(), gamma_p, beta_p, epsilon, relu);
                (prep.finish(out.output), out.mean, out.variance)
            }
        };
        Normalized {
            output,
            mean: Self::from_inner(mean),
            variance: Self::from_inner(variance),
        }
    }

    fn batch_norm_relu_backward(
        _forward: Forwarded<Self>,
        _grad: FloatTensor<Self>,
    ) -> NormGradients<Self> {
        unreachable!("the batch norm's backward pass is not differentiated twice")
    }
}

/// `[N, C, spatial]` of a contiguous float tensor, or `None` where the kernels do not apply
/// (another dtype, fewer than two dimensions).
fn planes(x: &FlexTensor) -> Option<(usize, usize, usize)> {
    let dims = x.shape();
    if x.dtype() != DType::F32 || dims.num_dims() < 2 {
        return None;
    }
    let (n, c) = (dims[0], dims[1]);
    Some((n, c, dims.num_elements() / (n * c).max(1)))
}

/// Per-channel `a, b` of `y = a x + b`: the normalisation and gamma, beta folded.
fn affine(gamma: &[f32], beta: &[f32], mean: &[f32], inv_std: &[f32]) -> Vec<(f32, f32)> {
    (0..gamma.len())
        .map(|c| {
            let a = gamma[c] * inv_std[c];
            (a, beta[c] - mean[c] * a)
        })
        .collect()
}

/// Planes per rayon task, so that small planes (7 x 7 in the last stage) do not each cost
/// a task.
fn min_planes(spatial: usize) -> usize {
    (16_384 / spatial.max(1)).max(1)
}

/// Sums over each channel's planes of `f(plane index within channel's data)`, in f64 across
/// planes and eight f32 lanes within one.
fn per_channel<F>(n: usize, c: usize, f: F) -> Vec<[f64; 2]>
where
    F: Fn(usize) -> [f64; 2] + Sync,
{
    (0..c)
        .into_par_iter()
        .map(|ch| {
            (0..n).fold([0.0; 2], |acc, b| {
                let s = f(b * c + ch);
                [acc[0] + s[0], acc[1] + s[1]]
            })
        })
        .collect()
}

/// `(sum, sum of squares)` of `plane - shift`, in eight f32 lanes.
fn plane_moments(plane: &[f32], shift: f32) -> [f64; 2] {
    let mut s = [0f32; 8];
    let mut q = [0f32; 8];
    let chunks = plane.chunks_exact(8);
    let tail = chunks.remainder();
    for chunk in chunks {
        for i in 0..8 {
            let d = chunk[i] - shift;
            s[i] += d;
            q[i] += d * d;
        }
    }
    let (mut s, mut q) = (
        s.iter().map(|&v| v as f64).sum::<f64>(),
        q.iter().map(|&v| v as f64).sum::<f64>(),
    );
    for &v in tail {
        let d = (v - shift) as f64;
        s += d;
        q += d * d;
    }
    [s, q]
}

/// `(sum of g, sum of g * (x - mean))` over a plane, `g` masked by the ReLU where `relu`.
fn plane_grad_sums(x: &[f32], g: &[f32], (a, b): (f32, f32), mean: f32, relu: bool) -> [f64; 2] {
    let mut s = [0f32; 8];
    let mut p = [0f32; 8];
    let (xc, gc) = (x.chunks_exact(8), g.chunks_exact(8));
    let (xt, gt) = (xc.remainder(), gc.remainder());
    for (xs, gs) in xc.zip(gc) {
        for i in 0..8 {
            let g = masked(gs[i], xs[i], a, b, relu);
            s[i] += g;
            p[i] += g * (xs[i] - mean);
        }
    }
    let (mut s, mut p) = (
        s.iter().map(|&v| v as f64).sum::<f64>(),
        p.iter().map(|&v| v as f64).sum::<f64>(),
    );
    for (&x, &g) in xt.iter().zip(gt) {
        let g = masked(g, x, a, b, relu);
        s += g as f64;
        p += (g * (x - mean)) as f64;
    }
    [s, p]
}

/// The gradient through the ReLU: zero where the forward pass's output `a x + b` was not
/// positive (the same expression, so the same mask).
#[inline(always)]
fn masked(g: f32, x: f32, a: f32, b: f32, relu: bool) -> f32 {
    match relu && x * a + b <= 0.0 {
        true => 0.0,
        false => g,
    }
}

impl BatchNormBackend for Flex {
    fn batch_norm_relu(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        epsilon: f64,
        relu: bool,
    ) -> Normalized<Self> {
        let Some((n, c, spatial)) = planes(&x) else {
            return composite(x, gamma, beta, epsilon, relu);
        };
        let shape = x.shape();
        let (x, gamma, beta) = (contiguous(x), contiguous(gamma), contiguous(beta));
        let xs = f32s(&x);
        let count = (n * spatial) as f64;
        // Moments about each channel's first value, which keeps E[x^2] - E[x]^2 exact
        // enough when the mean is large against the spread.
        let shifts: Vec<f32> = (0..c).map(|ch| xs[ch * spatial]).collect();
        let sums = per_channel(n, c, |p| {
            plane_moments(&xs[p * spatial..][..spatial], shifts[p % c])
        });
        let mut mean = Vec::with_capacity(c);
        let mut variance = Vec::with_capacity(c);
        for (ch, [s, q]) in sums.iter().enumerate() {
            let m = s / count;
            mean.push((shifts[ch] as f64 + m) as f32);
            variance.push((q / count - m * m).max(0.0) as f32);
        }
        let inv_std: Vec<f32> = variance
            .iter()
            .map(|&v| 1.0 / (v as f64 + epsilon).sqrt() as f32)
            .collect();
        let ab = affine(f32s(&gamma), f32s(&beta), &mean, &inv_std);
        // SAFETY: each plane's loop writes every element of it (`x` is as long).
        let out = unsafe {
            written_by_planes(xs.len(), spatial, min_planes(spatial), |p, o| {
                let (a, b) = ab[p % c];
                let x = &xs[p * spatial..][..o.len()];
                for (o, &x) in o.iter_mut().zip(x) {
                    let y = x * a + b;
                    o.write(match relu && y <= 0.0 {
                        true => 0.0,
                        false => y,
                    });
                }
            })
        };
        Normalized {
            output: tensor(out, shape),
            mean: tensor(mean, Shape::new([c])),
            variance: tensor(variance, Shape::new([c])),
        }
    }

    fn batch_norm_relu_backward(
        forward: Forwarded<Self>,
        grad: FloatTensor<Self>,
    ) -> NormGradients<Self> {
        let Some((n, c, spatial)) = planes(&forward.x) else {
            return composite_backward(forward, grad);
        };
        let (epsilon, relu) = (forward.epsilon, forward.relu);
        let shape = forward.x.shape();
        let x = contiguous(forward.x);
        let grad = contiguous(grad);
        let (gamma, beta) = (contiguous(forward.gamma), contiguous(forward.beta));
        let (mean, variance) = (contiguous(forward.mean), contiguous(forward.variance));
        let (xs, gs) = (f32s(&x), f32s(&grad));
        let (ms, vs) = (f32s(&mean), f32s(&variance));
        let inv_std: Vec<f32> = vs
            .iter()
            .map(|&v| 1.0 / (v as f64 + epsilon).sqrt() as f32)
            .collect();
        let ab = affine(f32s(&gamma), f32s(&beta), ms, &inv_std);
        let sums = per_channel(n, c, |p| {
            let r = p * spatial..(p + 1) * spatial;
            let ch = p % c;
            plane_grad_sums(&xs[r.clone()], &gs[r], ab[ch], ms[ch], relu)
        });
        let count = (n * spatial) as f64;
        // d beta = sum g; d gamma = sum g x_hat = inv_std sum g (x - mean);
        // d x = a (g - d beta / M - x_hat d gamma / M), x_hat = (x - mean) inv_std.
        let mut d_beta = Vec::with_capacity(c);
        let mut d_gamma = Vec::with_capacity(c);
        let mut terms = Vec::with_capacity(c);
        for (ch, [s, p]) in sums.iter().enumerate() {
            let istd = inv_std[ch] as f64;
            let dg = istd * p;
            d_beta.push(*s as f32);
            d_gamma.push(dg as f32);
            terms.push((ab[ch], (s / count) as f32, (istd * dg / count) as f32));
        }
        // SAFETY: each plane's loop writes every element of it (`x` and `g` are as long).
        let dx = unsafe {
            written_by_planes(xs.len(), spatial, min_planes(spatial), |p, d| {
                let ch = p % c;
                let ((a, b), g_mean, slope, m) = (terms[ch].0, terms[ch].1, terms[ch].2, ms[ch]);
                let (x, g) = (&xs[p * spatial..][..d.len()], &gs[p * spatial..][..d.len()]);
                for ((d, &x), &g) in d.iter_mut().zip(x).zip(g) {
                    let g = masked(g, x, a, b, relu);
                    d.write(a * (g - g_mean - (x - m) * slope));
                }
            })
        };
        NormGradients {
            x: tensor(dx, shape),
            gamma: tensor(d_gamma, Shape::new([c])),
            beta: tensor(d_beta, Shape::new([c])),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::kernels::conv::tests::{drawn, gap};
    use crate::rng::SplitMix;
    use burn::module::Param;
    use burn::nn::BatchNormConfig;
    use burn::tensor::{Device, Tensor};

    /// The fused operation against burn's batch norm and ReLU: output, running statistics and
    /// the gradients of the input, gamma and beta, on planes whose size is not a multiple of
    /// the kernels' eight lanes and channels whose mean is far from zero.
    #[test]
    fn equals_burns_batch_norm_and_relu() {
        let device = Device::flex().autodiff();
        let mut rng = SplitMix(3);
        for relu in [false, true] {
            let gamma = drawn(&mut rng, [4], [0.5, 1.5], &device);
            let beta = drawn(&mut rng, [4], [-0.8, 0.8], &device);
            // Two layers with their own parameters and running statistics.
            let layer = || {
                let mut bn = BatchNormConfig::new(4).init(&device);
                bn.gamma = Param::from_tensor(gamma.clone());
                bn.beta = Param::from_tensor(beta.clone());
                bn
            };
            let (bn, reference) = (layer(), layer());
            let base = drawn(&mut rng, [3, 4, 5, 7], [-3.5, 3.5], &device);
            let offset = Tensor::<1>::from_floats([0.0, 40.0, -3.0, 0.5], &device);
            let input = (base + offset.reshape([1, 4, 1, 1])).detach();
            let weights = drawn(&mut rng, [3, 4, 5, 7], [0.0, 1.0], &device);

            let x = input.clone().require_grad();
            let ours = fused(&bn, x.clone(), relu);
            let xr = input.require_grad();
            let theirs = reference.forward(xr.clone());
            let theirs = match relu {
                true => burn::tensor::activation::relu(theirs),
                false => theirs,
            };
            assert!(
                gap(theirs.clone(), ours.clone()) < 1e-5,
                "output, relu {relu}"
            );
            let g_ours = (ours * weights.clone()).sum().backward();
            let g_theirs = (theirs * weights).sum().backward();
            let grad = |t: &Tensor<4>, g| t.grad(g).expect("a gradient");
            assert!(
                gap(grad(&xr, &g_theirs), grad(&x, &g_ours)) < 1e-4,
                "input gradient, relu {relu}"
            );
            for (name, a, b) in [
                ("gamma", &reference.gamma, &bn.gamma),
                ("beta", &reference.beta, &bn.beta),
            ] {
                let (a, b) = (a.val(), b.val());
                let (ga, gb) = (a.grad(&g_theirs), b.grad(&g_ours));
                let (ga, gb) = (ga.expect("a gradient"), gb.expect("a gradient"));
                assert!(gap(ga, gb) < 1e-4, "{name} gradient, relu {relu}");
            }
            for (a, b) in [
                (&reference.running_mean, &bn.running_mean),
                (&reference.running_var, &bn.running_var),
            ] {
                assert!(
                    gap(a.value_sync(), b.value_sync()) < 1e-5,
                    "running statistics"
                );
            }
        }
    }
}
