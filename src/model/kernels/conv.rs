//! 2-D convolution without bias, as one operation of the backend with its own backward
//! pass: ResNet-18's convolutions in training (and batched evaluation).
//!
//! burn-flex convolves through a channels-last copy of the whole input (a scalar loop, on
//! one core) and patches of it, and burn derives the weights' gradient as a convolution of
//! the input by the output's gradient: for a 3x3 layer that is a product nine columns wide
//! and hundreds of thousands deep, after transposed copies of both operands. A training step
//! with ten 224 px frames per window spent most of its time there. Here every frame is one
//! product of its patches (im2col, straight from channels-first data, in the layout the
//! product wants) in each direction: `y = W cols`, `dW += dY colsᵀ`, `dcols = Wᵀ dY` then
//! scattered back (col2im); frames are shared out over rayon's threads, each with its own
//! gradient of the weights, summed at the end. The 3x3 convolutions of stride one (most of
//! ResNet-18's) run forward and back to the input by Winograd's F(4x4, 3x3) or F(2x2,
//! 3x3) instead ([`Winograd`], 4x or 2.25x fewer multiplies), each frame through a
//! channels-last copy, and (up to 256 channels) to the weights by F(2x2, 3x3) run the other
//! way ([`weight_gradient`], 2.25x fewer).

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::autodiff::{Autodiff, NodeId};
use burn::backend::flex::{Flex, FlexTensor};
use burn::backend::ops::ModuleOps;
use burn::backend::tensor::FloatTensor;
use burn::backend::{backend_extension, Backend, Dispatch, TensorMetadata};
use burn::nn::conv::Conv2d;
use burn::nn::PaddingConfig2d;
use burn::tensor::ops::ConvOptions;
use burn::tensor::{DType, Shape, Tensor};
use rayon::prelude::*;

use super::flex_host::{contiguous, f32s, tensor};
use super::product::{product, summed_over_threads};
use super::transpose::transpose;
use super::winograd::{gradient_pays, weight_gradient, Winograd};

/// The convolutions this operation covers: square kernels, one stride and one padding for
/// both axes, no dilation, no groups, no bias (ResNet's).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Square {
    pub stride: usize,
    pub padding: usize,
}

impl Square {
    /// `conv`'s shape, if it is one of these.
    fn of(conv: &Conv2d) -> Option<Square> {
        let [kh, kw] = conv.kernel_size;
        let padding = even_padding(&conv.padding)?;
        let plain = kh == kw
            && conv.stride[0] == conv.stride[1]
            && conv.dilation == [1, 1]
            && conv.groups == 1
            && conv.bias.is_none();
        plain.then_some(Square {
            stride: conv.stride[0],
            padding,
        })
    }

    fn options(self) -> ConvOptions<2> {
        ConvOptions::new([self.stride; 2], [self.padding; 2], [1, 1], 1)
    }
}

/// The padding of a config that pads all four sides alike (ResNet's), else `None`.
pub(super) fn even_padding(padding: &PaddingConfig2d) -> Option<usize> {
    match *padding {
        PaddingConfig2d::Explicit(t, l, b, r) if t == l && t == b && t == r => Some(t),
        PaddingConfig2d::Valid => Some(0),
        _ => None,
    }
}

/// The operation on each backend. The default bodies are burn's own convolution and its
/// gradients (for backends without a kernel of their own); Flex has its kernels below.
#[backend_extension(Flex, Autodiff, Cube: cfg(feature = "cuda"))]
pub trait ConvBackend: Backend {
    /// `x [N, Cin, H, W]` convolved with `weight [Cout, Cin, k, k]`.
    fn conv2d_square(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        stride: usize,
        padding: usize,
    ) -> FloatTensor<Self> {
        let options = Square { stride, padding }.options();
        Self::conv2d(x, weight, None, options)
    }

    /// The gradient of [`conv2d_square`](ConvBackend::conv2d_square) with respect to its
    /// input or its weights, given the gradient of its output.
    fn conv2d_square_grad(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        grad: FloatTensor<Self>,
        stride: usize,
        padding: usize,
        wrt: Wrt,
    ) -> FloatTensor<Self> {
        let options = Square { stride, padding }.options();
        match wrt {
            Wrt::Input => Self::conv2d_x_backward(x, weight, grad, options),
            Wrt::Weights => Self::conv2d_weight_backward(x, weight, grad, options),
        }
    }
}

/// Which gradient [`ConvBackend::conv2d_square_grad`] computes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Wrt {
    Input,
    Weights,
}

#[cfg(feature = "cuda")]
impl ConvBackend for burn::backend::Cube {}

/// `conv` applied to `x`: through this operation where it covers the convolution, else
/// burn's (the unit tests below hold the two equal).
pub fn conv2d(conv: &Conv2d, x: Tensor<4>) -> Tensor<4> {
    match Square::of(conv) {
        Some(square) => square_conv(conv, square, x),
        None => conv.forward(x),
    }
}

fn square_conv(conv: &Conv2d, square: Square, x: Tensor<4>) -> Tensor<4> {
    let y = <Dispatch as ConvBackend>::conv2d_square(
        x.into_dispatch(),
        conv.weight.val().into_dispatch(),
        square.stride,
        square.padding,
    );
    Tensor::from_dispatch(y)
}

#[derive(Debug)]
struct ConvSquare;

impl<B: Backend + ConvBackend> Backward<B, 2> for ConvSquare {
    /// The input (through the checkpointer), the weights, stride and padding.
    type State = (NodeId, FloatTensor<B>, usize, usize);

    fn backward(self, ops: Ops<Self::State, 2>, grads: &mut Gradients, ckpt: &mut Checkpointer) {
        let [node_x, node_w] = ops.parents;
        let grad = grads.consume::<B>(&ops.node);
        let (x, weight, stride, padding) = ops.state;
        let x = ckpt.retrieve_node_output::<FloatTensor<B>>(x);
        if let Some(node) = node_w {
            let (x, w, g) = (x.clone(), weight.clone(), grad.clone());
            let g = B::conv2d_square_grad(x, w, g, stride, padding, Wrt::Weights);
            grads.register::<B>(node.id, g);
        }
        if let Some(node) = node_x {
            let g = B::conv2d_square_grad(x, weight, grad, stride, padding, Wrt::Input);
            grads.register::<B>(node.id, g);
        }
    }
}

impl<B: Backend + ConvBackend, C: CheckpointStrategy> ConvBackend for Autodiff<B, C> {
    fn conv2d_square(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        stride: usize,
        padding: usize,
    ) -> FloatTensor<Self> {
        let prep = ConvSquare
            .prepare::<C>([x.node(), weight.node()])
            .compute_bound()
            .stateful();
        let w = weight.primitive().clone();
        match prep {
            OpsKind::Tracked(mut prep) => {
                let x_id = prep.checkpoint(&x);
                let y = B::conv2d_square(x.into_primitive(), w.clone(), stride, padding);
                prep.finish((x_id, w, stride, padding), y)
            }
            OpsKind::UnTracked(prep) => {
                prep.finish(B::conv2d_square(x.into_primitive(), w, stride, padding))
            }
        }
    }

    fn conv2d_square_grad(
        _x: FloatTensor<Self>,
        _weight: FloatTensor<Self>,
        _grad: FloatTensor<Self>,
        _stride: usize,
        _padding: usize,
        _wrt: Wrt,
    ) -> FloatTensor<Self> {
        unreachable!("the convolution's backward pass is not differentiated twice")
    }
}

/// The sizes of one convolution.
#[derive(Clone, Copy)]
struct Geometry {
    n: usize,
    cin: usize,
    h: usize,
    w: usize,
    cout: usize,
    k: usize,
    stride: usize,
    pad: usize,
    oh: usize,
    ow: usize,
}

impl Geometry {
    fn new(x: &Shape, weight: &Shape, stride: usize, pad: usize) -> Option<Geometry> {
        if x.num_dims() != 4
            || weight.num_dims() != 4
            || weight[1] != x[1]
            || weight[2] != weight[3]
        {
            return None;
        }
        let (h, w, k) = (x[2], x[3], weight[2]);
        // Empty maps or channels are left to burn (a frame of nothing cannot be split into).
        if [x[1], h, w, weight[0]].contains(&0) || stride == 0 || h + 2 * pad < k || w + 2 * pad < k
        {
            return None;
        }
        Some(Geometry {
            n: x[0],
            cin: x[1],
            h,
            w,
            cout: weight[0],
            k,
            stride,
            pad,
            oh: (h + 2 * pad - k) / stride + 1,
            ow: (w + 2 * pad - k) / stride + 1,
        })
    }

    /// A 3x3 convolution of stride and padding one (the output the input's size), on maps
    /// large enough that Winograd's pays.
    fn winograd(&self) -> bool {
        (self.k, self.stride, self.pad) == (3, 1, 1)
            && super::winograd::pays(self.cin, self.cout, self.n, (self.h, self.w))
    }

    /// Rows of the patch matrix: `Cin k k`.
    fn depth(&self) -> usize {
        self.cin * self.k * self.k
    }

    /// Columns of the patch matrix: output positions.
    fn positions(&self) -> usize {
        self.oh * self.ow
    }

    fn frame_in(&self) -> usize {
        self.cin * self.h * self.w
    }

    fn frame_out(&self) -> usize {
        self.cout * self.positions()
    }

    /// The output columns `ox` that read inside the input for kernel column `kx`.
    fn valid(&self, kx: usize) -> std::ops::Range<usize> {
        let lo = (self.pad.saturating_sub(kx)).div_ceil(self.stride);
        // ox * s + kx - p <= w - 1
        let hi = match (self.w + self.pad).checked_sub(kx + 1) {
            Some(top) => (top / self.stride + 1).min(self.ow),
            None => 0,
        };
        lo.min(hi)..hi
    }

    /// Frames convolved as one product: enough that it is [`COLUMNS`] output positions
    /// wide, and no more than leave every thread a group. ResNet's last stages on small
    /// frames have one or a few positions a frame, where a product per frame multiplied a
    /// matrix by a vector, reading all the weights for each frame.
    fn group(&self) -> usize {
        let share = self.n.div_ceil(rayon::current_num_threads());
        COLUMNS.div_ceil(self.positions()).min(share).max(1)
    }

    /// `f(first frame, dst, scratch)` for every group of frames, over rayon's threads:
    /// `dst` the group's `len` elements a frame of `out`, `scratch` the thread's own.
    fn groups<F>(&self, out: &mut [f32], len: usize, f: F)
    where
        F: Fn(usize, &mut [f32], &mut Scratch) + Send + Sync,
    {
        let group = self.group();
        out.par_chunks_mut((group * len).max(1))
            .enumerate()
            .for_each_init(Scratch::default, |s, (i, dst)| f(i * group, dst, s));
    }

    /// The patch matrix of frames `x [frames, Cin, H, W]` side by side: `cols [Cin k k,
    /// frames OH OW]`, row `(ci, ky, kx)`, zeros where the kernel reads the padding.
    fn im2col(&self, x: &[f32], cols: &mut Vec<f32>) {
        let (k, s, p, ow) = (self.k, self.stride, self.pad, self.ow);
        let frames = x.len() / self.frame_in();
        cols.resize(self.depth() * frames * self.positions(), 0.0);
        for (r, segments) in cols.chunks_exact_mut(frames * self.positions()).enumerate() {
            let (ci, ky, kx) = (r / (k * k), r / k % k, r % k);
            let valid = self.valid(kx);
            if valid.is_empty() {
                segments.fill(0.0);
                continue;
            }
            let first = valid.start * s + kx - p;
            for (row, x) in segments
                .chunks_exact_mut(self.positions())
                .zip(x.chunks_exact(self.frame_in()))
            {
                let plane = &x[ci * self.h * self.w..][..self.h * self.w];
                for (oy, out) in row.chunks_exact_mut(ow).enumerate() {
                    let iy = (oy * s + ky) as isize - p as isize;
                    if iy < 0 || iy >= self.h as isize {
                        out.fill(0.0);
                        continue;
                    }
                    let line = &plane[iy as usize * self.w..][..self.w];
                    out[..valid.start].fill(0.0);
                    out[valid.end..].fill(0.0);
                    match s {
                        1 => out[valid.clone()].copy_from_slice(&line[first..first + valid.len()]),
                        _ => {
                            for (o, i) in out[valid.clone()].iter_mut().zip((first..).step_by(s)) {
                                *o = line[i];
                            }
                        }
                    }
                }
            }
        }
    }

    /// The adjoint of [`im2col`](Geometry::im2col): adds each patch entry back onto the
    /// input position it was read from.
    fn col2im(&self, cols: &[f32], x: &mut [f32]) {
        let (k, s, p, ow) = (self.k, self.stride, self.pad, self.ow);
        x.fill(0.0);
        let width = x.len() / self.frame_in() * self.positions();
        for (r, segments) in cols.chunks_exact(width).enumerate() {
            let (ci, ky, kx) = (r / (k * k), r / k % k, r % k);
            let valid = self.valid(kx);
            if valid.is_empty() {
                continue;
            }
            let first = valid.start * s + kx - p;
            for (row, x) in segments
                .chunks_exact(self.positions())
                .zip(x.chunks_exact_mut(self.frame_in()))
            {
                let plane = &mut x[ci * self.h * self.w..][..self.h * self.w];
                for (oy, out) in row.chunks_exact(ow).enumerate() {
                    let iy = (oy * s + ky) as isize - p as isize;
                    if iy < 0 || iy >= self.h as isize {
                        continue;
                    }
                    let line = &mut plane[iy as usize * self.w..][..self.w];
                    for (&o, i) in out[valid.clone()].iter().zip((first..).step_by(s)) {
                        line[i] += o;
                    }
                }
            }
        }
    }
}

/// Output positions a product of [`Geometry::group`] spans at least.
const COLUMNS: usize = 256;

/// What one thread reuses from group to group.
#[derive(Default)]
struct Scratch {
    /// The group's patch matrix.
    cols: Vec<f32>,
    /// An output or gradient `[C, frames OH OW]`, the group's frames side by side.
    side: Vec<f32>,
}

/// `[frames, c, p]` as `[c, frames p]` in `out`; `src` itself for one frame.
fn side_by_side<'a>(src: &'a [f32], (c, p): (usize, usize), out: &'a mut Vec<f32>) -> &'a [f32] {
    let frames = src.len() / (c * p);
    if frames <= 1 {
        return src;
    }
    out.resize(src.len(), 0.0);
    for (f, frame) in src.chunks_exact(c * p).enumerate() {
        for (ch, plane) in frame.chunks_exact(p).enumerate() {
            out[(ch * frames + f) * p..][..p].copy_from_slice(plane);
        }
    }
    out
}

/// The inverse of [`side_by_side`]: `side [c, frames p]` into `dst [frames, c, p]`.
fn frame_by_frame(side: &[f32], (c, p): (usize, usize), dst: &mut [f32]) {
    let frames = dst.len() / (c * p);
    for (f, frame) in dst.chunks_exact_mut(c * p).enumerate() {
        for (ch, plane) in frame.chunks_exact_mut(p).enumerate() {
            plane.copy_from_slice(&side[(ch * frames + f) * p..][..p]);
        }
    }
}

/// The geometry of convolving `x` by `weight`, or `None` where the kernels do not apply
/// (another dtype or shape).
fn prepared(
    x: &FlexTensor,
    weight: &FlexTensor,
    stride: usize,
    padding: usize,
) -> Option<Geometry> {
    let ok = x.dtype() == DType::F32 && weight.dtype() == DType::F32;
    ok.then(|| Geometry::new(&x.shape(), &weight.shape(), stride, padding))
        .flatten()
}

impl ConvBackend for Flex {
    fn conv2d_square(
        x: FlexTensor,
        weight: FlexTensor,
        stride: usize,
        padding: usize,
    ) -> FlexTensor {
        let Some(g) = prepared(&x, &weight, stride, padding) else {
            return Flex::conv2d(x, weight, None, Square { stride, padding }.options());
        };
        let (x, weight) = (contiguous(x), contiguous(weight));
        let (xs, ws) = (f32s(&x), f32s(&weight));
        if g.winograd() {
            let y = winograd(g, xs, ws, (g.cin, g.cout));
            return tensor(y, Shape::new([g.n, g.cout, g.oh, g.ow]));
        }
        let (depth, positions) = (g.depth(), g.positions());
        let mut y = vec![0f32; g.n * g.frame_out()];
        g.groups(&mut y, g.frame_out(), |b, y, s| {
            let frames = y.len() / g.frame_out();
            let width = frames * positions;
            g.im2col(
                &xs[b * g.frame_in()..][..frames * g.frame_in()],
                &mut s.cols,
            );
            let dst = match frames {
                1 => &mut *y,
                _ => {
                    s.side.resize(g.cout * width, 0.0);
                    &mut s.side[..]
                }
            };
            let dims = (g.cout, width, depth);
            product(
                dims,
                (dst, width),
                false,
                ws,
                (depth, 1),
                &s.cols,
                (width, 1),
            );
            if frames > 1 {
                frame_by_frame(&s.side, (g.cout, positions), y);
            }
        });
        tensor(y, Shape::new([g.n, g.cout, g.oh, g.ow]))
    }

    fn conv2d_square_grad(
        x: FlexTensor,
        weight: FlexTensor,
        grad: FlexTensor,
        stride: usize,
        padding: usize,
        wrt: Wrt,
    ) -> FlexTensor {
        let geometry =
            prepared(&x, &weight, stride, padding).filter(|_| grad.dtype() == DType::F32);
        match (geometry, wrt) {
            (Some(g), Wrt::Input) => input_grad(g, x.shape(), weight, grad),
            (Some(g), Wrt::Weights) => weight_grad(g, x, weight.shape(), grad),
            (None, Wrt::Input) => {
                Flex::conv2d_x_backward(x, weight, grad, Square { stride, padding }.options())
            }
            (None, Wrt::Weights) => {
                Flex::conv2d_weight_backward(x, weight, grad, Square { stride, padding }.options())
            }
        }
    }
}

/// `dx`: per frame `dcols = Wᵀ dY`, scattered back onto the input (col2im).
fn input_grad(g: Geometry, shape: Shape, weight: FlexTensor, grad: FlexTensor) -> FlexTensor {
    let weight = contiguous(weight);
    let grad = contiguous(grad);
    let (ws, gs) = (f32s(&weight), f32s(&grad));
    if g.winograd() {
        // dX is dY correlated with the weights flipped in both axes, their channels
        // swapped (`[cin, cout, 3, 3]`): again a 3x3 convolution, stride and padding one.
        let mut flipped = vec![0f32; ws.len()];
        for (r, filter) in ws.chunks_exact(9).enumerate() {
            let (o, i) = (r / g.cin, r % g.cin);
            for (t, v) in filter.iter().enumerate() {
                flipped[(i * g.cout + o) * 9 + 8 - t] = *v;
            }
        }
        return tensor(winograd(g, gs, &flipped, (g.cout, g.cin)), shape);
    }
    let (depth, positions) = (g.depth(), g.positions());
    let mut dx = vec![0f32; g.n * g.frame_in()];
    g.groups(&mut dx, g.frame_in(), |b, dx, s| {
        let frames = dx.len() / g.frame_in();
        let width = frames * positions;
        let dy = &gs[b * g.frame_out()..][..frames * g.frame_out()];
        let dy = side_by_side(dy, (g.cout, positions), &mut s.side);
        // dcols [Cin k k, frames OH OW] = Wᵀ [Cin k k, Cout] dY [Cout, frames OH OW]
        s.cols.resize(depth * width, 0.0);
        product(
            (depth, width, g.cout),
            (&mut s.cols, width),
            false,
            ws,
            (1, depth),
            dy,
            (width, 1),
        );
        g.col2im(&s.cols, dx);
    });
    tensor(dx, shape)
}

/// The frames of `xs` (`[n, cin, h, w]`) convolved with `weight` (`[cout, cin, 3, 3]`,
/// stride and padding one) by Winograd's minimal filtering, each frame through a
/// channels-last copy: `[n, cout, h, w]`.
fn winograd(g: Geometry, xs: &[f32], weight: &[f32], (cin, cout): (usize, usize)) -> Vec<f32> {
    let conv = Winograd::new(weight, cin, cout, None);
    let plane = g.h * g.w;
    let mut y = vec![0f32; g.n * cout * plane];
    y.par_chunks_mut(cout * plane)
        .enumerate()
        .for_each_init(Vec::new, |last, (b, dst)| {
            last.resize(plane * cin, 0.0);
            transpose(&xs[b * cin * plane..][..cin * plane], cin, last);
            transpose(&conv.forward(last, (g.h, g.w), None, false), plane, dst);
        });
    y
}

/// `dW`: the sum over frames of `dY colsᵀ`, each thread summing its own frames; for the
/// 3x3 convolutions that go by Winograd's forward, by its blocks as well.
fn weight_grad(g: Geometry, x: FlexTensor, shape: Shape, grad: FlexTensor) -> FlexTensor {
    let x = contiguous(x);
    let grad = contiguous(grad);
    let (xs, gs) = (f32s(&x), f32s(&grad));
    if g.winograd() && gradient_pays(g.cin, g.cout) {
        let dw = weight_gradient(xs, gs, (g.cin, g.cout), (g.h, g.w));
        return tensor(dw, shape);
    }
    let (depth, positions) = (g.depth(), g.positions());
    let group = g.group();
    let dw = summed_over_threads(g.n, g.cout * depth, |run, dw| {
        let mut s = Scratch::default();
        for b in run.clone().step_by(group) {
            let frames = group.min(run.end - b);
            let width = frames * positions;
            g.im2col(
                &xs[b * g.frame_in()..][..frames * g.frame_in()],
                &mut s.cols,
            );
            let dy = &gs[b * g.frame_out()..][..frames * g.frame_out()];
            let dy = side_by_side(dy, (g.cout, positions), &mut s.side);
            // dW [Cout, Cin k k] += dY [Cout, frames OH OW] colsᵀ [frames OH OW, Cin k k]
            let dims = (g.cout, depth, width);
            product(dims, (dw, depth), true, dy, (width, 1), &s.cols, (1, width));
        }
    });
    tensor(dw, shape)
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use burn::module::Param;
    use burn::nn::conv::Conv2dConfig;
    use burn::tensor::{Device, TensorData};

    use crate::rng::SplitMix;

    /// A tensor of `shape` drawn uniformly from `[lo, hi)` by the test's own `rng`, not by
    /// the device's generator, which the tests running beside it draw from too (so that a
    /// failure repeats).
    pub(in crate::model) fn drawn<const D: usize>(
        rng: &mut SplitMix,
        shape: [usize; D],
        [lo, hi]: [f64; 2],
        device: &Device,
    ) -> Tensor<D> {
        let values: Vec<f32> = (0..shape.iter().product())
            .map(|_| rng.uniform(lo, hi) as f32)
            .collect();
        Tensor::from_data(TensorData::new(values, shape), device)
    }

    /// The largest difference between two tensors, against the first one's scale.
    pub(in crate::model) fn gap<const D: usize>(a: Tensor<D>, b: Tensor<D>) -> f32 {
        let scale = a.clone().abs().max().into_scalar::<f32>().max(1e-3);
        (a - b).abs().max().into_scalar::<f32>() / scale
    }

    /// Ours against burn's convolution, forward and both gradients, for the shapes ResNet
    /// has (7x7 stride 2, 3x3 strides 1 and 2, 1x1 stride 2) on odd sizes.
    #[test]
    fn equals_burns_convolution() {
        let device = Device::flex().autodiff();
        let mut rng = SplitMix(11);
        // 3x3 of stride one: Winograd's on the 17 x 18 maps, the direct product on the
        // 9 x 10 ones, where it does not pay (asserted below).
        let cases = [
            (7, 2, 3, 13),
            (3, 1, 1, 9),
            (3, 1, 1, 17),
            (3, 2, 1, 10),
            (1, 2, 0, 7),
        ];
        let mut winograd = Vec::new();
        for (k, stride, pad, size) in cases {
            let mut conv = Conv2dConfig::new([3, 5], [k, k])
                .with_stride([stride, stride])
                .with_padding(PaddingConfig2d::Explicit(pad, pad, pad, pad))
                .with_bias(false)
                .init(&device);
            let weight = drawn(&mut rng, [5, 3, k, k], [-0.5, 0.5], &device);
            conv.weight = Param::from_tensor(weight);
            let square = Square::of(&conv).expect("a square convolution");
            let input = drawn(&mut rng, [2, 3, size, size + 1], [-1.0, 1.0], &device);
            let geometry = Geometry::new(&input.shape(), &conv.weight.shape(), stride, pad);
            winograd.push(geometry.expect("a geometry").winograd());
            let x = input.clone().require_grad();
            let xr = input.require_grad();
            let ours = square_conv(&conv, square, x.clone());
            let theirs = conv.forward(xr.clone());
            assert_eq!(ours.dims(), theirs.dims());
            assert!(
                gap(theirs.clone(), ours.clone()) < 1e-5,
                "output, k {k} stride {stride}"
            );
            let upstream = drawn(&mut rng, ours.dims(), [-1.0, 1.0], &device);
            let g_ours = (ours * upstream.clone()).sum().backward();
            let g_theirs = (theirs * upstream).sum().backward();
            let input_grad = |t: &Tensor<4>, g| t.grad(g).expect("a gradient");
            assert!(
                gap(input_grad(&xr, &g_theirs), input_grad(&x, &g_ours)) < 1e-5,
                "input gradient, k {k}"
            );
            let w = conv.weight.val();
            let (wt, wo) = (w.grad(&g_theirs), w.grad(&g_ours));
            assert!(
                gap(wt.expect("a gradient"), wo.expect("a gradient")) < 1e-5,
                "weight gradient, k {k}"
            );
        }
        assert_eq!(winograd, [false, false, true, false, false]);
    }
}
