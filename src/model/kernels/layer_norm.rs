//! Layer normalisation as one operation of the backend with its own backward pass: the
//! training path of every transformer layer's norms.
//!
//! burn's autodiff has no layer norm of its own: it records burn's composite (two means,
//! a subtraction, a square, a square root, a division, the scale and the shift), each an
//! element-wise pass over the activation with an allocation, and about twice as many
//! backwards. Here each direction is one pass over the rows (two over each row, which
//! stays in the cache), the rows shared out over rayon's threads. The forward pass keeps
//! each row's mean and reciprocal deviation for the backward one.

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
use burn::nn::LayerNorm;
use burn::tensor::{DType, Shape, Tensor};
use rayon::prelude::*;

use super::flex_host::{contiguous, f32s, tensor};
use super::vector_math::{sum, sum_zip};

/// The epsilon of burn's `LayerNormConfig` default, which every transformer layer uses
/// (burn keeps a layer's own private).
pub const NORM_EPSILON: f32 = 1e-5;

/// Rows per rayon task: a task of a few hundred kilobytes.
const ROWS_PER_TASK: usize = 64;

/// What the forward pass hands out: the output and each row's mean and `1 / sqrt(var +
/// epsilon)`, which the backward pass needs.
#[derive(ExtensionType)]
pub struct Normed<B: Backend> {
    pub output: FloatTensor<B>,
    pub mean: FloatTensor<B>,
    pub rstd: FloatTensor<B>,
}

/// The gradients of [`Normed::output`] with respect to the input, gamma and beta.
#[derive(ExtensionType)]
pub struct NormedGradients<B: Backend> {
    pub x: FloatTensor<B>,
    pub gamma: FloatTensor<B>,
    pub beta: FloatTensor<B>,
}

/// The operation on each backend. The default bodies compose burn's own operations (they
/// serve backends without a kernel of their own); Flex has its kernels below.
#[backend_extension(Flex, Autodiff, Cube: cfg(feature = "cuda"))]
pub trait LayerNormBackend: Backend {
    /// `gamma * (x - mean) * rstd + beta` over the last axis, with each row's mean and
    /// biased variance.
    fn layer_norm_rows(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        epsilon: f64,
    ) -> Normed<Self> {
        composite(x, gamma, beta, epsilon)
    }

    /// The gradients of [`layer_norm_rows`](LayerNormBackend::layer_norm_rows), given its
    /// input, gamma, the rows' statistics it returned and the gradient of its output.
    fn layer_norm_rows_backward(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        mean: FloatTensor<Self>,
        rstd: FloatTensor<Self>,
        grad: FloatTensor<Self>,
    ) -> NormedGradients<Self> {
        composite_backward(x, gamma, mean, rstd, grad)
    }
}

#[cfg(feature = "cuda")]
impl LayerNormBackend for burn::backend::Cube {}

/// The last axis's size and the shape of the rows' statistics (the last axis kept, 1).
fn row_shape(x: &Shape) -> (usize, Shape) {
    let rank = x.num_dims();
    let mut stats = x.clone();
    stats[rank - 1] = 1;
    (x[rank - 1], stats)
}

/// `t` reshaped to broadcast along the last axis of a tensor of `rank` dimensions.
fn along_last<B: Backend>(t: FloatTensor<B>, rank: usize, width: usize) -> FloatTensor<B> {
    let mut dims = vec![1; rank];
    dims[rank - 1] = width;
    B::float_reshape(t, Shape::from(dims))
}

/// The operation out of burn's own: burn's layer norm, with the rows' statistics kept.
fn composite<B: Backend>(
    x: FloatTensor<B>,
    gamma: FloatTensor<B>,
    beta: FloatTensor<B>,
    epsilon: f64,
) -> Normed<B> {
    let shape = x.shape();
    let (rank, width) = (shape.num_dims(), shape[shape.num_dims() - 1]);
    let last = rank - 1;
    let mean = B::float_mean_dim(x.clone(), last);
    let centered = B::float_sub(x, mean.clone());
    let var = B::float_mean_dim(B::float_mul(centered.clone(), centered.clone()), last);
    let rstd = B::float_recip(B::float_sqrt(B::float_add_scalar(var, epsilon.into())));
    let normalized = B::float_mul(centered, rstd.clone());
    let scaled = B::float_mul(normalized, along_last::<B>(gamma, rank, width));
    Normed {
        output: B::float_add(scaled, along_last::<B>(beta, rank, width)),
        mean,
        rstd,
    }
}

/// The gradients out of burn's own operations: with `x̂ = (x - mean) rstd` and `h = g
/// gamma`, `dx = rstd (h - mean(h) - x̂ mean(h x̂))`, `dgamma = Σ g x̂`, `dbeta = Σ g`.
fn composite_backward<B: Backend>(
    x: FloatTensor<B>,
    gamma: FloatTensor<B>,
    mean: FloatTensor<B>,
    rstd: FloatTensor<B>,
    grad: FloatTensor<B>,
) -> NormedGradients<B> {
    let shape = x.shape();
    let (rank, width) = (shape.num_dims(), shape[shape.num_dims() - 1]);
    let last = rank - 1;
    let x_hat = B::float_mul(B::float_sub(x, mean), rstd.clone());
    let h = B::float_mul(grad.clone(), along_last::<B>(gamma, rank, width));
    let h_mean = B::float_mean_dim(h.clone(), last);
    let hx_mean = B::float_mean_dim(B::float_mul(h.clone(), x_hat.clone()), last);
    let dx = B::float_sub(
        B::float_sub(h, h_mean),
        B::float_mul(x_hat.clone(), hx_mean),
    );
    let rows = Shape::new([shape.num_elements() / width.max(1), width]);
    let column_sum = |t: FloatTensor<B>| {
        let sums = B::float_sum_dim(B::float_reshape(t, rows.clone()), 0);
        B::float_reshape(sums, Shape::new([width]))
    };
    NormedGradients {
        x: B::float_mul(dx, rstd),
        gamma: column_sum(B::float_mul(grad.clone(), x_hat)),
        beta: column_sum(grad),
    }
}

/// `ln` applied to `x`. In training (an autodiff device) through this operation, else
/// burn's `ln.forward` (the unit tests below hold the two equal). A layer without a bias,
/// which the transformers here never have, also takes burn's.
pub fn layer_norm<const D: usize>(ln: &LayerNorm, x: Tensor<D>) -> Tensor<D> {
    let Some(beta) = ln.beta.as_ref().filter(|_| x.device().is_autodiff()) else {
        return ln.forward(x);
    };
    let out = <Dispatch as LayerNormBackend>::layer_norm_rows(
        x.into_dispatch(),
        ln.gamma.val().into_dispatch(),
        beta.val().into_dispatch(),
        NORM_EPSILON as f64,
    );
    Tensor::from_dispatch(out.output)
}

#[derive(Debug)]
struct LayerNormRows;

/// What the backward pass keeps: the input, gamma and the rows' statistics.
type Saved<B> = (
    FloatTensor<B>,
    FloatTensor<B>,
    FloatTensor<B>,
    FloatTensor<B>,
);

impl<B: Backend + LayerNormBackend> Backward<B, 3> for LayerNormRows {
    type State = Saved<B>;

    fn backward(self, ops: Ops<Self::State, 3>, grads: &mut Gradients, _: &mut Checkpointer) {
        let [node_x, node_gamma, node_beta] = ops.parents;
        let grad = grads.consume::<B>(&ops.node);
        let (x, gamma, mean, rstd) = ops.state;
        let g = B::layer_norm_rows_backward(x, gamma, mean, rstd, grad);
        for (node, value) in [(node_x, g.x), (node_gamma, g.gamma), (node_beta, g.beta)] {
            if let Some(node) = node {
                grads.register::<B>(node.id, value);
            }
        }
    }
}

impl<B: Backend + LayerNormBackend, C: CheckpointStrategy> LayerNormBackend for Autodiff<B, C> {
    fn layer_norm_rows(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        epsilon: f64,
    ) -> Normed<Self> {
        let prep = LayerNormRows
            .prepare::<C>([x.node(), gamma.node(), beta.node()])
            .compute_bound()
            .stateful();
        let (x_p, gamma_p) = (x.primitive().clone(), gamma.primitive().clone());
        let beta_p = beta.primitive().clone();
        let (output, mean, rstd) = match prep {
            OpsKind::Tracked(prep) => {
                let out = B::layer_norm_rows(x_p.clone(), gamma_p.clone(), beta_p, epsilon);
                let state = (x_p, gamma_p, out.mean.clone(), out.rstd.clone());
                (prep.finish(state, out.output), out.mean, out.rstd)
            }
            OpsKind::UnTracked(prep) => {
                let out = B::layer_norm_rows(x_p, gamma_p, beta_p, epsilon);
                (prep.finish(out.output), out.mean, out.rstd)
            }
        };
        Normed {
            output,
            mean: Self::from_inner(mean),
            rstd: Self::from_inner(rstd),
        }
    }

    fn layer_norm_rows_backward(
        _x: FloatTensor<Self>,
        _gamma: FloatTensor<Self>,
        _mean: FloatTensor<Self>,
        _rstd: FloatTensor<Self>,
        _grad: FloatTensor<Self>,
    ) -> NormedGradients<Self> {
        unreachable!("the layer norm's backward pass is not differentiated twice")
    }
}

/// Whether the kernels apply: `f32` tensors of at least one dimension with rows.
fn applies(x: &FlexTensor) -> bool {
    x.dtype() == DType::F32 && x.shape().num_dims() >= 1 && x.shape().num_elements() > 0
}

/// A row's mean and `1 / sqrt(biased variance + epsilon)`, as burn's composite takes them.
fn row_stats(row: &[f32], epsilon: f32) -> (f32, f32) {
    let d = row.len() as f32;
    let mean = sum(row) / d;
    let var = sum_zip(row, row, |v, _| (v - mean) * (v - mean)) / d;
    (mean, 1.0 / (var + epsilon).sqrt())
}

impl LayerNormBackend for Flex {
    fn layer_norm_rows(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        epsilon: f64,
    ) -> Normed<Self> {
        if !applies(&x) {
            return composite(x, gamma, beta, epsilon);
        }
        let shape = x.shape();
        let (width, stats_shape) = row_shape(&shape);
        let (x, gamma, beta) = (contiguous(x), contiguous(gamma), contiguous(beta));
        let (xs, gs, bs) = (f32s(&x), f32s(&gamma), f32s(&beta));
        let rows = xs.len() / width;
        let mut out = vec![0f32; xs.len()];
        let mut stats = vec![(0f32, 0f32); rows];
        out.par_chunks_mut(width * ROWS_PER_TASK)
            .zip(xs.par_chunks(width * ROWS_PER_TASK))
            .zip(stats.par_chunks_mut(ROWS_PER_TASK))
            .for_each(|((o, x), s)| {
                for ((o, x), s) in o.chunks_exact_mut(width).zip(x.chunks_exact(width)).zip(s) {
                    let (mean, rstd) = row_stats(x, epsilon as f32);
                    *s = (mean, rstd);
                    for (((o, &x), &g), &b) in o.iter_mut().zip(x).zip(gs).zip(bs) {
                        *o = (x - mean) * rstd * g + b;
                    }
                }
            });
        let (mean, rstd) = stats.into_iter().unzip();
        Normed {
            output: tensor(out, shape),
            mean: tensor(mean, stats_shape.clone()),
            rstd: tensor(rstd, stats_shape),
        }
    }

    fn layer_norm_rows_backward(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        mean: FloatTensor<Self>,
        rstd: FloatTensor<Self>,
        grad: FloatTensor<Self>,
    ) -> NormedGradients<Self> {
        if !applies(&x) {
            return composite_backward(x, gamma, mean, rstd, grad);
        }
        let shape = x.shape();
        let (width, _) = row_shape(&shape);
        let (x, gamma, grad) = (contiguous(x), contiguous(gamma), contiguous(grad));
        let (mean, rstd) = (contiguous(mean), contiguous(rstd));
        let (xs, gammas, gs) = (f32s(&x), f32s(&gamma), f32s(&grad));
        let (means, rstds) = (f32s(&mean), f32s(&rstd));
        let d = width as f32;
        let mut dx = vec![0f32; xs.len()];
        // Each task's sums of g x̂ and g over its rows, added in task order: a run repeats.
        let partials: Vec<(Vec<f32>, Vec<f32>)> = dx
            .par_chunks_mut(width * ROWS_PER_TASK)
            .zip(xs.par_chunks(width * ROWS_PER_TASK))
            .zip(gs.par_chunks(width * ROWS_PER_TASK))
            .enumerate()
            .map(|(task, ((dx, x), g))| {
                let mut d_gamma = vec![0f32; width];
                let mut d_beta = vec![0f32; width];
                let mut h = vec![0f32; width];
                let rows = dx.chunks_exact_mut(width).zip(x.chunks_exact(width));
                for (r, ((dx, x), g)) in rows.zip(g.chunks_exact(width)).enumerate() {
                    let row = task * ROWS_PER_TASK + r;
                    let (m, s) = (means[row], rstds[row]);
                    // The sums in lanes (vector code), over `h = g gamma`.
                    h.iter_mut()
                        .zip(g.iter().zip(gammas))
                        .for_each(|(h, (&g, &gamma))| *h = g * gamma);
                    let h_sum = sum(&h);
                    let hx_sum = sum_zip(&h, x, |h, x| h * (x - m) * s);
                    let (h_mean, hx_mean) = (h_sum / d, hx_sum / d);
                    let lanes = dx.iter_mut().zip(x).zip(g).zip(gammas);
                    let sums = d_gamma.iter_mut().zip(d_beta.iter_mut());
                    for ((((dx, &x), &g), &gamma), (dg, db)) in lanes.zip(sums) {
                        let x_hat = (x - m) * s;
                        *dx = s * (g * gamma - h_mean - x_hat * hx_mean);
                        *dg += g * x_hat;
                        *db += g;
                    }
                }
                (d_gamma, d_beta)
            })
            .collect();
        let mut d_gamma = vec![0f32; width];
        let mut d_beta = vec![0f32; width];
        for (pg, pb) in &partials {
            for (a, b) in d_gamma.iter_mut().zip(pg) {
                *a += b;
            }
            for (a, b) in d_beta.iter_mut().zip(pb) {
                *a += b;
            }
        }
        NormedGradients {
            x: tensor(dx, shape),
            gamma: tensor(d_gamma, Shape::new([width])),
            beta: tensor(d_beta, Shape::new([width])),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::kernels::conv::tests::gap;
    use burn::module::Param;
    use burn::nn::LayerNormConfig;
    use burn::tensor::Device;

    /// The operation against burn's layer norm: output and the gradients of the input,
    /// gamma and beta, over more rows than one task takes (the partial sums), rows whose
    /// mean is away from zero and a spread small enough that the epsilon shows.
    #[test]
    fn equals_burns_layer_norm() {
        // Drawn on the host: the device's generator is shared with the tests beside this one,
        // whose draws once gave rows so narrow for their mean (a spread of 0.02 about a mean
        // of up to ~6) that f32's rounding in either norm passed the tolerance. A spread of
        // 0.05 still lets the epsilon show (it moves `rstd` by 0.2%).
        let device = Device::flex().autodiff();
        let mut rng = crate::rng::SplitMix(7);
        let mut draw = |dims: Vec<usize>, f: &mut dyn FnMut(&mut crate::rng::SplitMix) -> f64| {
            let v: Vec<f32> = (0..dims.iter().product())
                .map(|_| f(&mut rng) as f32)
                .collect();
            burn::tensor::TensorData::new(v, dims)
        };
        let width = 24;
        let gamma =
            Tensor::<1>::from_data(draw(vec![width], &mut |r| r.uniform(0.5, 1.5)), &device);
        let beta = Tensor::<1>::from_data(draw(vec![width], &mut |r| 0.5 * r.gaussian()), &device);
        let layer = || {
            let mut ln = LayerNormConfig::new(width).init(&device);
            ln.gamma = Param::from_tensor(gamma.clone());
            ln.beta = ln.beta.map(|_| Param::from_tensor(beta.clone()));
            ln
        };
        let (ln, reference) = (layer(), layer());
        let base = Tensor::<3>::from_data(
            draw(vec![3, 50, width], &mut |r| 0.05 * r.gaussian()),
            &device,
        );
        let offset = Tensor::<3>::from_data(draw(vec![3, 50, 1], &mut |r| r.gaussian()), &device);
        let input = (base + offset).detach();
        let weights = Tensor::<3>::from_data(
            draw(vec![3, 50, width], &mut |r| r.uniform(0.0, 1.0)),
            &device,
        );

        let x = input.clone().require_grad();
        let ours = layer_norm(&ln, x.clone());
        let xr = input.require_grad();
        let theirs = reference.forward(xr.clone());
        assert!(gap(theirs.clone(), ours.clone()) < 1e-5, "output");
        let g_ours = (ours * weights.clone()).sum().backward();
        let g_theirs = (theirs * weights).sum().backward();
        let grad = |t: &Tensor<3>, g| t.grad(g).expect("a gradient");
        assert!(
            gap(grad(&xr, &g_theirs), grad(&x, &g_ours)) < 1e-4,
            "input gradient"
        );
        let beta_of = |l: &LayerNorm| l.beta.as_ref().expect("a bias").val();
        for (name, a, b) in [
            ("gamma", reference.gamma.val(), ln.gamma.val()),
            ("beta", beta_of(&reference), beta_of(&ln)),
        ] {
            let (ga, gb) = (a.grad(&g_theirs), b.grad(&g_ours));
            let (ga, gb) = (ga.expect("a gradient"), gb.expect("a gradient"));
            assert!(gap(ga, gb) < 1e-4, "{name} gradient");
        }
    }

    /// The composite the other backends take computes what the Flex kernels do, both ways.
    #[test]
    fn the_composite_is_the_kernel() {
        use crate::model::kernels::flex_host::{self, uniform};
        let mut rng = crate::rng::SplitMix(9);
        let x = uniform(&mut rng, &[2, 70, 16], 1.0, 5.0);
        let g = uniform(&mut rng, &[2, 70, 16], -2.0, 2.0);
        let gamma = uniform(&mut rng, &[16], -1.0, 3.0);
        let beta = uniform(&mut rng, &[16], -2.0, 2.0);
        let close = |a: FlexTensor, b: FlexTensor, what: &str| {
            let gap = flex_host::gap(a, b);
            assert!(gap < 1e-5, "{what}: {gap} of the scale");
        };
        let ours = Flex::layer_norm_rows(x.clone(), gamma.clone(), beta.clone(), 1e-5);
        let theirs = composite::<Flex>(x.clone(), gamma.clone(), beta, 1e-5);
        close(theirs.output, ours.output, "output");
        close(theirs.mean, ours.mean.clone(), "mean");
        close(theirs.rstd, ours.rstd.clone(), "rstd");
        let (m, s) = (ours.mean, ours.rstd);
        let back = Flex::layer_norm_rows_backward(
            x.clone(),
            gamma.clone(),
            m.clone(),
            s.clone(),
            g.clone(),
        );
        let reference = composite_backward::<Flex>(x, gamma, m, s, g);
        close(reference.x, back.x, "input gradient");
        close(reference.gamma, back.gamma, "gamma gradient");
        close(reference.beta, back.beta, "beta gradient");
    }
}
