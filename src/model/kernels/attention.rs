//! Multi-head scaled dot-product attention as one operation of the backend with its own
//! backward pass: every attention of the transformers, in training and out of it.
//!
//! Written with burn's operations, a training step's attention split the projected
//! queries, keys and values into heads (a swap of axes, copied before each multiply and
//! again for each gradient), recorded the scores, their scaling, the softmax, a dropout
//! mask as a tensor and the product with the values, and merged the heads back with
//! another copy. Here the operands stay `[batch, tokens, width]` as the projections give
//! them: each head's multiplies read its columns in place (by their strides) and write
//! its columns of the output, the softmax is kept for the backward pass, and the dropout
//! mask is drawn where it is used, twice from the same seed instead of stored.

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
use burn::tensor::{DType, Shape, Tensor, TensorData};
use rayon::prelude::*;

use super::dropout::Dropping;
use super::flex_host::{contiguous, f32s, tensor};
use super::product::product;
use super::vector_math::{dot, exp, map_in_place, max, sum};

/// What the forward pass hands out: the output `[B, N, D]` and the attention weights
/// `[B, heads, N, M]` before dropout, which the backward pass needs.
#[derive(ExtensionType)]
pub struct Attended<B: Backend> {
    pub output: FloatTensor<B>,
    pub weights: FloatTensor<B>,
}

/// The gradients of [`Attended::output`] with respect to the queries, keys and values.
#[derive(ExtensionType)]
pub struct AttendedGradients<B: Backend> {
    pub q: FloatTensor<B>,
    pub k: FloatTensor<B>,
    pub v: FloatTensor<B>,
}

/// The operation on each backend. The default bodies compose burn's own operations (they
/// serve backends without a kernel of their own); Flex has its kernels below.
#[backend_extension(Flex, Autodiff, Cube: cfg(feature = "cuda"))]
pub trait AttentionBackend: Backend {
    /// Queries `q [B, N, D]` attending to keys `k` and values `v` `[B, M, D]` in `heads`
    /// heads of `D / heads` columns: per head `dropout(softmax(q kᵀ / sqrt(D / heads))) v`,
    /// the heads' outputs side by side in `[B, N, D]`.
    fn attention_heads(
        q: FloatTensor<Self>,
        k: FloatTensor<Self>,
        v: FloatTensor<Self>,
        heads: usize,
        dropping: Dropping,
    ) -> Attended<Self> {
        composite(q, k, v, heads, dropping)
    }

    /// The gradients of [`attention_heads`](AttentionBackend::attention_heads), given its
    /// inputs, the weights it returned and the gradient of its output.
    fn attention_heads_backward(
        q: FloatTensor<Self>,
        k: FloatTensor<Self>,
        v: FloatTensor<Self>,
        weights: FloatTensor<Self>,
        grad: FloatTensor<Self>,
        heads: usize,
        dropping: Dropping,
    ) -> AttendedGradients<Self> {
        composite_backward(q, k, v, weights, grad, heads, dropping)
    }
}

#[cfg(feature = "cuda")]
impl AttentionBackend for burn::backend::Cube {}

/// `[B, L, D]` to its heads, `[B, heads, L, D / heads]`.
fn split<B: Backend>(x: FloatTensor<B>, heads: usize) -> FloatTensor<B> {
    let s = x.shape();
    let shape = Shape::new([s[0], s[1], heads, s[2] / heads]);
    B::float_swap_dims(B::float_reshape(x, shape), 1, 2)
}

/// `[B, heads, L, d]` back to `[B, L, heads d]`.
fn merge<B: Backend>(x: FloatTensor<B>) -> FloatTensor<B> {
    let s = x.shape();
    let shape = Shape::new([s[0], s[2], s[1] * s[3]]);
    B::float_reshape(B::float_swap_dims(x, 1, 2), shape)
}

/// The dropout masks `[B, heads, N, M]` as a tensor on `like`'s device.
fn mask_tensor<B: Backend>(like: &FloatTensor<B>, dropping: Dropping) -> FloatTensor<B> {
    let s = like.shape();
    let len = s[2] * s[3];
    let masks = dropping.masks(s[0] * s[1], len);
    B::float_from_data(TensorData::new(masks, s), &like.device())
}

/// `1 / sqrt(d)` for heads of `d` columns.
fn scale_of(width: usize, heads: usize) -> f32 {
    1.0 / ((width / heads.max(1)).max(1) as f32).sqrt()
}

/// The scores' scale for `[B, L, D]` operands, and the operands split into heads.
fn heads_of<B: Backend, const N: usize>(
    x: [FloatTensor<B>; N],
    heads: usize,
) -> (f32, [FloatTensor<B>; N]) {
    let scale = scale_of(x[0].shape()[2], heads);
    (scale, x.map(|t| split::<B>(t, heads)))
}

/// The operation out of burn's own.
fn composite<B: Backend>(
    q: FloatTensor<B>,
    k: FloatTensor<B>,
    v: FloatTensor<B>,
    heads: usize,
    dropping: Dropping,
) -> Attended<B> {
    let (scale, [q, k, v]) = heads_of::<B, 3>([q, k, v], heads);
    let scores = B::float_mul_scalar(B::float_matmul(q, B::float_transpose(k)), scale.into());
    let weights = B::softmax(scores, 3);
    let attended = match dropping.active() {
        true => B::float_mul(weights.clone(), mask_tensor::<B>(&weights, dropping)),
        false => weights.clone(),
    };
    Attended {
        output: merge::<B>(B::float_matmul(attended, v)),
        weights,
    }
}

/// The gradients out of burn's own operations: with `P` the weights, `P'` them after
/// dropout and `G` the output's gradient (per head), `dV = P'ᵀ G`, `dP' = G Vᵀ`, `dP =
/// dP' mask`, `dS = P (dP - Σ dP P) scale`, `dQ = dS K`, `dK = dSᵀ Q`.
fn composite_backward<B: Backend>(
    q: FloatTensor<B>,
    k: FloatTensor<B>,
    v: FloatTensor<B>,
    weights: FloatTensor<B>,
    grad: FloatTensor<B>,
    heads: usize,
    dropping: Dropping,
) -> AttendedGradients<B> {
    let (scale, [q, k, v, g]) = heads_of::<B, 4>([q, k, v, grad], heads);
    let mask = dropping
        .active()
        .then(|| mask_tensor::<B>(&weights, dropping));
    let attended = match &mask {
        Some(m) => B::float_mul(weights.clone(), m.clone()),
        None => weights.clone(),
    };
    let dv = B::float_matmul(B::float_transpose(attended), g.clone());
    let mut dp = B::float_matmul(g, B::float_transpose(v));
    if let Some(m) = mask {
        dp = B::float_mul(dp, m);
    }
    let dot = B::float_sum_dim(B::float_mul(dp.clone(), weights.clone()), 3);
    let ds = B::float_mul_scalar(B::float_mul(weights, B::float_sub(dp, dot)), scale.into());
    AttendedGradients {
        q: merge::<B>(B::float_matmul(ds.clone(), k)),
        k: merge::<B>(B::float_matmul(B::float_transpose(ds), q)),
        v: merge::<B>(dv),
    }
}

/// Multi-head attention of `q [B, N, D]` over keys `k` and values `v` `[B, M, D]` (the
/// projections, before any split into heads): `[B, N, D]`, the heads side by side.
pub fn attention_heads(
    q: Tensor<3>,
    k: Tensor<3>,
    v: Tensor<3>,
    heads: usize,
    dropping: Dropping,
) -> Tensor<3> {
    let out = <Dispatch as AttentionBackend>::attention_heads(
        q.into_dispatch(),
        k.into_dispatch(),
        v.into_dispatch(),
        heads,
        dropping,
    );
    Tensor::from_dispatch(out.output)
}

#[derive(Debug)]
struct AttentionHeads {
    heads: usize,
    dropping: Dropping,
}

/// What the backward pass keeps: the queries, keys, values and the weights.
type Saved<B> = (
    FloatTensor<B>,
    FloatTensor<B>,
    FloatTensor<B>,
    FloatTensor<B>,
);

impl<B: Backend + AttentionBackend> Backward<B, 3> for AttentionHeads {
    type State = Saved<B>;

    fn backward(self, ops: Ops<Self::State, 3>, grads: &mut Gradients, _: &mut Checkpointer) {
        let [node_q, node_k, node_v] = ops.parents;
        let grad = grads.consume::<B>(&ops.node);
        let (q, k, v, weights) = ops.state;
        let g = B::attention_heads_backward(q, k, v, weights, grad, self.heads, self.dropping);
        for (node, value) in [(node_q, g.q), (node_k, g.k), (node_v, g.v)] {
            if let Some(node) = node {
                grads.register::<B>(node.id, value);
            }
        }
    }
}

impl<B: Backend + AttentionBackend, C: CheckpointStrategy> AttentionBackend for Autodiff<B, C> {
    fn attention_heads(
        q: FloatTensor<Self>,
        k: FloatTensor<Self>,
        v: FloatTensor<Self>,
        heads: usize,
        dropping: Dropping,
    ) -> Attended<Self> {
        let prep = AttentionHeads { heads, dropping }
            .prepare::<C>([q.node(), k.node(), v.node()])
            .compute_bound()
            .stateful();
        let (qp, kp, vp) = (
            q.primitive().clone(),
            k.primitive().clone(),
            v.primitive().clone(),
        );
        let (output, weights) = match prep {
            OpsKind::Tracked(prep) => {
                let out = B::attention_heads(qp.clone(), kp.clone(), vp.clone(), heads, dropping);
                let state = (qp, kp, vp, out.weights.clone());
                (prep.finish(state, out.output), out.weights)
            }
            OpsKind::UnTracked(prep) => {
                let out = B::attention_heads(qp, kp, vp, heads, dropping);
                (prep.finish(out.output), out.weights)
            }
        };
        Attended {
            output,
            weights: Self::from_inner(weights),
        }
    }

    fn attention_heads_backward(
        _q: FloatTensor<Self>,
        _k: FloatTensor<Self>,
        _v: FloatTensor<Self>,
        _weights: FloatTensor<Self>,
        _grad: FloatTensor<Self>,
        _heads: usize,
        _dropping: Dropping,
    ) -> AttendedGradients<Self> {
        unreachable!("the attention's backward pass is not differentiated twice")
    }
}

/// The sizes the kernels work in: batch, queries, keys, width, heads.
#[derive(Debug, Clone, Copy)]
struct Sizes {
    b: usize,
    n: usize,
    m: usize,
    d: usize,
    heads: usize,
}

impl Sizes {
    /// The sizes, where the kernels apply: `f32` operands of rank 3 that agree, and a
    /// width the heads divide.
    fn of(q: &FlexTensor, k: &FlexTensor, v: &FlexTensor, heads: usize) -> Option<Sizes> {
        let (qs, ks, vs) = (q.shape(), k.shape(), v.shape());
        let f32s = [q, k, v].iter().all(|t| t.dtype() == DType::F32);
        let ranks = qs.num_dims() == 3 && ks.num_dims() == 3 && vs.num_dims() == 3;
        if !f32s || !ranks || heads == 0 {
            return None;
        }
        let s = Sizes {
            b: qs[0],
            n: qs[1],
            m: ks[1],
            d: qs[2],
            heads,
        };
        let agree = ks[0] == s.b && ks[2] == s.d && vs[0] == s.b && vs[1] == s.m;
        (agree && vs[2] == s.d && s.d.is_multiple_of(heads)).then_some(s)
    }

    fn dk(&self) -> usize {
        self.d / self.heads
    }

    fn block(&self) -> usize {
        self.n * self.m
    }
}

/// `x` after `dropping`'s mask of block `block`: `x` itself when nothing drops, else the
/// masked copy in `scratch`.
fn dropped<'a>(
    dropping: Dropping,
    block: usize,
    x: &'a [f32],
    scratch: &'a mut Vec<f32>,
) -> &'a [f32] {
    if !dropping.active() {
        return x;
    }
    scratch.resize(x.len(), 0.0);
    dropping.apply(block, x, scratch);
    scratch
}

/// Each row of `s` (`width` wide) to `softmax(scale s)`, in place.
fn softmax_rows(s: &mut [f32], width: usize, scale: f32) {
    for row in s.chunks_exact_mut(width) {
        let max = max(row);
        map_in_place(row, |v| exp((v - max) * scale));
        let inv = 1.0 / sum(row);
        row.iter_mut().for_each(|v| *v *= inv);
    }
}

impl AttentionBackend for Flex {
    fn attention_heads(
        q: FloatTensor<Self>,
        k: FloatTensor<Self>,
        v: FloatTensor<Self>,
        heads: usize,
        dropping: Dropping,
    ) -> Attended<Self> {
        let Some(z) = Sizes::of(&q, &k, &v, heads) else {
            return composite(q, k, v, heads, dropping);
        };
        let (q, k, v) = (contiguous(q), contiguous(k), contiguous(v));
        let (qs, ks, vs) = (f32s(&q), f32s(&k), f32s(&v));
        let (dk, block, scale) = (z.dk(), z.block(), scale_of(z.d, heads));
        let mut out = vec![0f32; z.b * z.n * z.d];
        let mut weights = vec![0f32; z.b * heads * block];
        // A window per task: it owns its rows of the output and its heads' weights.
        out.par_chunks_mut((z.n * z.d).max(1))
            .zip(weights.par_chunks_mut((heads * block).max(1)))
            .enumerate()
            .for_each(|(b, (out, weights))| {
                let (q, k, v) = (
                    &qs[b * z.n * z.d..][..z.n * z.d],
                    &ks[b * z.m * z.d..][..z.m * z.d],
                    &vs[b * z.m * z.d..][..z.m * z.d],
                );
                let mut scratch = Vec::new();
                for (h, p) in weights.chunks_exact_mut(block.max(1)).enumerate() {
                    let c = h * dk;
                    // S = Q_h K_hᵀ, then the softmax of each row in place.
                    let (q, k) = (&q[c..], &k[c..]);
                    product((z.n, z.m, dk), (p, z.m), false, q, (z.d, 1), k, (1, z.d));
                    softmax_rows(p, z.m, scale);
                    let attended = dropped(dropping, b * heads + h, p, &mut scratch);
                    // The head's columns of the output: P' V_h.
                    let dst = (&mut out[c..], z.d);
                    product(
                        (z.n, dk, z.m),
                        dst,
                        false,
                        attended,
                        (z.m, 1),
                        &v[c..],
                        (z.d, 1),
                    );
                }
            });
        Attended {
            output: tensor(out, Shape::new([z.b, z.n, z.d])),
            weights: tensor(weights, Shape::new([z.b, heads, z.n, z.m])),
        }
    }

    fn attention_heads_backward(
        q: FloatTensor<Self>,
        k: FloatTensor<Self>,
        v: FloatTensor<Self>,
        weights: FloatTensor<Self>,
        grad: FloatTensor<Self>,
        heads: usize,
        dropping: Dropping,
    ) -> AttendedGradients<Self> {
        let Some(z) = Sizes::of(&q, &k, &v, heads) else {
            return composite_backward(q, k, v, weights, grad, heads, dropping);
        };
        let (q, k, v) = (contiguous(q), contiguous(k), contiguous(v));
        let (weights, grad) = (contiguous(weights), contiguous(grad));
        let (qs, ks, vs, ps, gs) = (f32s(&q), f32s(&k), f32s(&v), f32s(&weights), f32s(&grad));
        let (dk, block, scale) = (z.dk(), z.block(), scale_of(z.d, heads));
        let (rows_q, rows_k) = (z.n * z.d, z.m * z.d);
        let mut dq = vec![0f32; z.b * rows_q];
        let (mut dks, mut dvs) = (vec![0f32; z.b * rows_k], vec![0f32; z.b * rows_k]);
        dq.par_chunks_mut(rows_q.max(1))
            .zip(dks.par_chunks_mut(rows_k.max(1)))
            .zip(dvs.par_chunks_mut(rows_k.max(1)))
            .enumerate()
            .for_each(|(b, ((dq, dk_b), dv_b))| {
                let (q, k, v) = (
                    &qs[b * rows_q..][..rows_q],
                    &ks[b * rows_k..][..rows_k],
                    &vs[b * rows_k..][..rows_k],
                );
                let g = &gs[b * rows_q..][..rows_q];
                let (mut dpd, mut scratch, mut dp_masked) =
                    (vec![0f32; block], Vec::new(), Vec::new());
                for h in 0..heads {
                    let (c, p, block_id) = (
                        h * dk,
                        &ps[(b * heads + h) * block..][..block],
                        b * heads + h,
                    );
                    // dP' = G_h V_hᵀ
                    let (gh, vh) = (&g[c..], &v[c..]);
                    product(
                        (z.n, z.m, dk),
                        (&mut dpd, z.m),
                        false,
                        gh,
                        (z.d, 1),
                        vh,
                        (1, z.d),
                    );
                    // dV_h = P'ᵀ G_h
                    let attended = dropped(dropping, block_id, p, &mut scratch);
                    let dst = (&mut dv_b[c..], z.d);
                    product((z.m, dk, z.n), dst, false, attended, (1, z.m), gh, (z.d, 1));
                    // dS = P (dP - Σ dP P) scale, with dP = dP' mask (in place).
                    dropped(dropping, block_id, &dpd, &mut dp_masked);
                    let dp: &mut [f32] = match dropping.active() {
                        true => &mut dp_masked,
                        false => &mut dpd,
                    };
                    let rows = dp
                        .chunks_exact_mut(z.m.max(1))
                        .zip(p.chunks_exact(z.m.max(1)));
                    for (dp, p) in rows {
                        let dot = dot(dp, p);
                        dp.iter_mut()
                            .zip(p)
                            .for_each(|(d, &p)| *d = p * (*d - dot) * scale);
                    }
                    // dQ_h = dS K_h, dK_h = dSᵀ Q_h
                    let dst = (&mut dq[c..], z.d);
                    product((z.n, dk, z.m), dst, false, dp, (z.m, 1), &k[c..], (z.d, 1));
                    let dst = (&mut dk_b[c..], z.d);
                    product((z.m, dk, z.n), dst, false, dp, (1, z.m), &q[c..], (z.d, 1));
                }
            });
        AttendedGradients {
            q: tensor(dq, Shape::new([z.b, z.n, z.d])),
            k: tensor(dks, Shape::new([z.b, z.m, z.d])),
            v: tensor(dvs, Shape::new([z.b, z.m, z.d])),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::kernels::conv::tests::gap;
    use crate::rng::SplitMix;
    use burn::tensor::Device;

    /// The operation against burn's own operations on an autodiff device (heads split,
    /// scores, softmax, the same dropout mask, heads merged): the output and the three
    /// gradients, with and without dropout, queries fewer than keys.
    #[test]
    fn equals_burns_attention() {
        // Drawn on the host: the device's generator is shared with the tests beside this one.
        let device = Device::flex().autodiff();
        let mut rng = SplitMix(6);
        let (b, n, m, d, heads) = (3, 7, 13, 24, 4);
        let mut rand = |s: [usize; 3]| {
            let v: Vec<f32> = (0..s.iter().product())
                .map(|_| rng.uniform(-2.5, 2.5) as f32)
                .collect();
            Tensor::<3>::from_data(TensorData::new(v, s), &device)
        };
        let (q0, k0, v0) = (rand([b, n, d]), rand([b, m, d]), rand([b, m, d]));
        let weights = rand([b, n, d]);
        for dropping in [
            Dropping::NONE,
            Dropping {
                prob: 0.3,
                seed: 17,
            },
        ] {
            let leaf = |t: &Tensor<3>| t.clone().detach().require_grad();
            let (q, k, v) = (leaf(&q0), leaf(&k0), leaf(&v0));
            let ours = attention_heads(q.clone(), k.clone(), v.clone(), heads, dropping);
            let (qr, kr, vr) = (leaf(&q0), leaf(&k0), leaf(&v0));
            let split =
                |x: Tensor<3>, len: usize| x.reshape([b, len, heads, d / heads]).swap_dims(1, 2);
            let scores = split(qr.clone(), n)
                .matmul(split(kr.clone(), m).transpose())
                .div_scalar(((d / heads) as f32).sqrt());
            let mut p = burn::tensor::activation::softmax(scores, 3);
            if dropping.active() {
                let mask = dropping.masks(b * heads, n * m);
                p = p * Tensor::<4>::from_data(TensorData::new(mask, [b, heads, n, m]), &device);
            }
            let theirs = p
                .matmul(split(vr.clone(), m))
                .swap_dims(1, 2)
                .reshape([b, n, d]);
            assert!(gap(theirs.clone(), ours.clone()) < 1e-5, "output");
            let g_ours = (ours * weights.clone()).sum().backward();
            let g_theirs = (theirs * weights.clone()).sum().backward();
            for (ours, theirs, what) in [(&q, &qr, "q"), (&k, &kr, "k"), (&v, &vr, "v")] {
                let a = theirs.grad(&g_theirs).expect("a gradient");
                let b = ours.grad(&g_ours).expect("a gradient");
                assert!(gap(a, b) < 1e-5, "{what} gradient, {dropping:?}");
            }
        }
    }

    /// The composite forward and backward the other backends take are the Flex kernels.
    #[test]
    fn the_composite_is_the_kernel() {
        use crate::model::kernels::flex_host::{self, uniform};
        let mut rng = SplitMix(7);
        let (q, k) = (
            uniform(&mut rng, &[2, 5, 16], -2.0, 2.0),
            uniform(&mut rng, &[2, 9, 16], -2.0, 2.0),
        );
        let v = uniform(&mut rng, &[2, 9, 16], -2.0, 2.0);
        let g = uniform(&mut rng, &[2, 5, 16], -2.0, 2.0);
        let dropping = Dropping {
            prob: 0.25,
            seed: 3,
        };
        let ours = Flex::attention_heads(q.clone(), k.clone(), v.clone(), 2, dropping);
        let theirs = composite::<Flex>(q.clone(), k.clone(), v.clone(), 2, dropping);
        assert!(flex_host::gap(theirs.output, ours.output) < 1e-6, "output");
        assert!(
            flex_host::gap(theirs.weights, ours.weights.clone()) < 1e-6,
            "weights"
        );
        let w = ours.weights;
        let a = Flex::attention_heads_backward(
            q.clone(),
            k.clone(),
            v.clone(),
            w.clone(),
            g.clone(),
            2,
            dropping,
        );
        let b = composite_backward::<Flex>(q, k, v, w, g, 2, dropping);
        for (a, b, what) in [(a.q, b.q, "q"), (a.k, b.k, "k"), (a.v, b.v, "v")] {
            assert!(flex_host::gap(b, a) < 1e-5, "{what}");
        }
    }
}
