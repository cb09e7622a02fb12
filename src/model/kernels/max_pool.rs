//! 2-D max pooling (square window, one stride and padding for both axes) as one operation
//! of the backend with its own backward pass: ResNet-18's pool after its first convolution
//! in training.
//!
//! burn-flex pools with a 64-bit index per output, for the backward pass to scatter the
//! gradient by: on 160 frames of 224 px that is 256 MB written and read back each step, and
//! its forward loop took 6% of a training step with images. Here the forward pass takes the
//! maximum of each window's rows first (whole rows at a time, in vector code) and then of
//! its columns, and stores nothing: the backward pass finds each window's maximum again as
//! the first element equal to the output, in row-major order (PyTorch's choice among
//! ties), from the input and output the graph keeps anyway.

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::autodiff::Autodiff;
use burn::backend::flex::Flex;
use burn::backend::tensor::FloatTensor;
use burn::backend::{backend_extension, Backend, Dispatch, TensorMetadata};
use burn::nn::pool::MaxPool2d;
use burn::tensor::{DType, IntDType, Shape, Tensor};
use rayon::prelude::*;

use super::conv::even_padding;
use super::flex_host::{contiguous, f32s, tensor};

/// The window: `k x k`, moved `stride` at a time over the input padded by `padding`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Window {
    pub k: usize,
    pub stride: usize,
    pub padding: usize,
}

impl Window {
    /// `pool`'s window, if it is one of these (square, no dilation, no ceil mode).
    fn of(pool: &MaxPool2d) -> Option<Window> {
        let [kh, kw] = pool.kernel_size;
        let padding = even_padding(&pool.padding)?;
        let plain = kh == kw
            && pool.stride[0] == pool.stride[1]
            && pool.dilation == [1, 1]
            && !pool.ceil_mode;
        plain.then_some(Window {
            k: kh,
            stride: pool.stride[0],
            padding,
        })
    }

    fn burn(self) -> ([usize; 2], [usize; 2], [usize; 2], [usize; 2], bool) {
        let (k, s, p) = (self.k, self.stride, self.padding);
        ([k, k], [s, s], [p, p], [1, 1], false)
    }
}

/// The operation on each backend. The default bodies are burn's own pool and its gradient
/// (for backends without a kernel of their own); Flex has its kernels below.
#[backend_extension(Flex, Autodiff, Cube: cfg(feature = "cuda"))]
pub trait MaxPoolBackend: Backend {
    /// The maximum of each window of `x [N, C, H, W]`.
    fn max_pool_square(
        x: FloatTensor<Self>,
        k: usize,
        stride: usize,
        padding: usize,
    ) -> FloatTensor<Self> {
        burns_forward::<Self>(x, Window { k, stride, padding })
    }

    /// The gradient of [`max_pool_square`](MaxPoolBackend::max_pool_square) with respect to
    /// `x`, given its output (`_y`: Flex's kernel finds the maxima by it; burn's pools
    /// again) and the gradient `grad` of that output.
    fn max_pool_square_backward(
        x: FloatTensor<Self>,
        _y: FloatTensor<Self>,
        grad: FloatTensor<Self>,
        k: usize,
        stride: usize,
        padding: usize,
    ) -> FloatTensor<Self> {
        burns_backward::<Self>(x, grad, Window { k, stride, padding })
    }
}

#[cfg(feature = "cuda")]
impl MaxPoolBackend for burn::backend::Cube {}

/// burn's pool.
fn burns_forward<B: Backend>(x: FloatTensor<B>, w: Window) -> FloatTensor<B> {
    let (k, s, p, d, ceil) = w.burn();
    B::max_pool2d(x, k, s, p, d, ceil)
}

/// burn's gradient of its pool: the pool again with indices, scattered back by them.
fn burns_backward<B: Backend>(
    x: FloatTensor<B>,
    grad: FloatTensor<B>,
    w: Window,
) -> FloatTensor<B> {
    let (k, s, p, d, ceil) = w.burn();
    let pooled = B::max_pool2d_with_indices(x.clone(), k, s, p, d, ceil, IntDType::I64);
    B::max_pool2d_with_indices_backward(x, k, s, p, d, ceil, grad, pooled.indices).x_grad
}

/// `pool` applied to `x`: through this operation where it covers the pool, else burn's
/// (the unit tests below hold the two equal).
pub fn max_pool2d(pool: &MaxPool2d, x: Tensor<4>) -> Tensor<4> {
    match Window::of(pool) {
        Some(w) => Tensor::from_dispatch(<Dispatch as MaxPoolBackend>::max_pool_square(
            x.into_dispatch(),
            w.k,
            w.stride,
            w.padding,
        )),
        None => pool.forward(x),
    }
}

#[derive(Debug)]
struct MaxPoolSquare;

impl<B: Backend + MaxPoolBackend> Backward<B, 1> for MaxPoolSquare {
    /// The input, the output and the window.
    type State = (FloatTensor<B>, FloatTensor<B>, Window);

    fn backward(self, ops: Ops<Self::State, 1>, grads: &mut Gradients, _: &mut Checkpointer) {
        let [node_x] = ops.parents;
        let grad = grads.consume::<B>(&ops.node);
        let (x, y, w) = ops.state;
        if let Some(node) = node_x {
            let dx = B::max_pool_square_backward(x, y, grad, w.k, w.stride, w.padding);
            grads.register::<B>(node.id, dx);
        }
    }
}

impl<B: Backend + MaxPoolBackend, C: CheckpointStrategy> MaxPoolBackend for Autodiff<B, C> {
    fn max_pool_square(
        x: FloatTensor<Self>,
        k: usize,
        stride: usize,
        padding: usize,
    ) -> FloatTensor<Self> {
        let prep = MaxPoolSquare
            .prepare::<C>([x.node()])
            .compute_bound()
            .stateful();
        match prep {
            OpsKind::Tracked(prep) => {
                let input = x.primitive().clone();
                let y = B::max_pool_square(input.clone(), k, stride, padding);
                let w = Window { k, stride, padding };
                prep.finish((input, y.clone(), w), y)
            }
            OpsKind::UnTracked(prep) => {
                prep.finish(B::max_pool_square(x.into_primitive(), k, stride, padding))
            }
        }
    }

    fn max_pool_square_backward(
        _x: FloatTensor<Self>,
        _y: FloatTensor<Self>,
        _grad: FloatTensor<Self>,
        _k: usize,
        _stride: usize,
        _padding: usize,
    ) -> FloatTensor<Self> {
        unreachable!("the max pool's backward pass is not differentiated twice")
    }
}

/// The sizes of one pool over planes of `h x w`.
#[derive(Clone, Copy)]
struct Plane {
    h: usize,
    w: usize,
    oh: usize,
    ow: usize,
    window: Window,
}

impl Plane {
    /// `None` where the kernels do not apply: another rank, an empty plane, a window
    /// larger than the padded plane, or padding of half the window or more (a window of
    /// nothing but padding).
    fn new(shape: &Shape, window: Window) -> Option<Plane> {
        let Window { k, stride, padding } = window;
        if shape.num_dims() != 4 || stride == 0 || k == 0 || 2 * padding >= k {
            return None;
        }
        let (h, w) = (shape[2], shape[3]);
        if h == 0 || w == 0 || h + 2 * padding < k || w + 2 * padding < k {
            return None;
        }
        Some(Plane {
            h,
            w,
            oh: (h + 2 * padding - k) / stride + 1,
            ow: (w + 2 * padding - k) / stride + 1,
            window,
        })
    }

    /// The input indices `lo..hi` of output index `o`'s window along an axis of `len`.
    fn span(&self, o: usize, len: usize) -> std::ops::Range<usize> {
        let start = o * self.window.stride;
        let lo = start.saturating_sub(self.window.padding);
        let hi = (start + self.window.k - self.window.padding).min(len);
        lo..hi
    }

    /// One plane's pool: `rows` is scratch of one input row.
    fn forward(&self, x: &[f32], y: &mut [f32], rows: &mut Vec<f32>) {
        rows.resize(self.w, 0.0);
        for (oy, out) in y.chunks_exact_mut(self.ow).enumerate() {
            let span = self.span(oy, self.h);
            rows.copy_from_slice(&x[span.start * self.w..][..self.w]);
            for r in span.start + 1..span.end {
                let row = &x[r * self.w..][..self.w];
                rows.iter_mut().zip(row).for_each(|(m, v)| *m = m.max(*v));
            }
            for (ox, o) in out.iter_mut().enumerate() {
                *o = rows[self.span(ox, self.w)]
                    .iter()
                    .fold(f32::NEG_INFINITY, |m, v| m.max(*v));
            }
        }
    }

    /// One plane's gradient: each output's gradient onto the first element of its window
    /// (row by row) that equals the output.
    fn backward(&self, x: &[f32], y: &[f32], grad: &[f32], dx: &mut [f32]) {
        for oy in 0..self.oh {
            let rows = self.span(oy, self.h);
            for ox in 0..self.ow {
                let o = oy * self.ow + ox;
                let cols = self.span(ox, self.w);
                let first = rows.clone().find_map(|r| {
                    let at = r * self.w;
                    cols.clone().map(|c| at + c).find(|&i| x[i] == y[o])
                });
                if let Some(i) = first {
                    dx[i] += grad[o];
                }
            }
        }
    }
}

impl MaxPoolBackend for Flex {
    fn max_pool_square(
        x: FloatTensor<Self>,
        k: usize,
        stride: usize,
        padding: usize,
    ) -> FloatTensor<Self> {
        let window = Window { k, stride, padding };
        let plane = Plane::new(&x.shape(), window).filter(|_| x.dtype() == DType::F32);
        let Some(p) = plane else {
            return burns_forward::<Flex>(x, window);
        };
        let shape = x.shape();
        let x = contiguous(x);
        let xs = f32s(&x);
        let mut y = vec![0f32; shape[0] * shape[1] * p.oh * p.ow];
        y.par_chunks_mut(p.oh * p.ow)
            .zip(xs.par_chunks(p.h * p.w))
            .for_each_init(Vec::new, |rows, (y, x)| p.forward(x, y, rows));
        tensor(y, Shape::new([shape[0], shape[1], p.oh, p.ow]))
    }

    fn max_pool_square_backward(
        x: FloatTensor<Self>,
        y: FloatTensor<Self>,
        grad: FloatTensor<Self>,
        k: usize,
        stride: usize,
        padding: usize,
    ) -> FloatTensor<Self> {
        let window = Window { k, stride, padding };
        let f32s_all = [&x, &y, &grad].iter().all(|t| t.dtype() == DType::F32);
        let plane = Plane::new(&x.shape(), window)
            .filter(|p| f32s_all && y.shape() == grad.shape() && y.shape()[2..] == [p.oh, p.ow]);
        let Some(p) = plane else {
            return burns_backward::<Flex>(x, grad, window);
        };
        let shape = x.shape();
        let (x, y, grad) = (contiguous(x), contiguous(y), contiguous(grad));
        let (xs, ys, gs) = (f32s(&x), f32s(&y), f32s(&grad));
        let (plane_in, plane_out) = (p.h * p.w, p.oh * p.ow);
        let mut dx = vec![0f32; xs.len()];
        dx.par_chunks_mut(plane_in)
            .zip(xs.par_chunks(plane_in))
            .zip(ys.par_chunks(plane_out).zip(gs.par_chunks(plane_out)))
            .for_each(|((dx, x), (y, g))| p.backward(x, y, g, dx));
        tensor(dx, shape)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::kernels::conv::tests::{drawn, gap};
    use burn::nn::pool::MaxPool2dConfig;
    use burn::nn::PaddingConfig2d;
    use burn::tensor::{Device, TensorData};

    /// The operation against burn's pool on an autodiff device, output and gradient of the
    /// input, on windows of ResNet's shape and others, odd sides and padding included.
    #[test]
    fn equals_burns_max_pool() {
        let device = Device::flex().autodiff();
        let mut rng = crate::rng::SplitMix(3);
        for (k, s, p, [n, c, h, w]) in [
            (3, 2, 1, [2, 3, 15, 12]),
            (3, 2, 1, [1, 2, 16, 16]),
            (2, 2, 0, [2, 2, 9, 7]),
            (3, 1, 1, [1, 3, 5, 8]),
            (5, 3, 2, [1, 1, 11, 13]),
        ] {
            let input = drawn(&mut rng, [n, c, h, w], [-2.0, 2.0], &device);
            let pool = MaxPool2dConfig::new([k, k])
                .with_strides([s, s])
                .with_padding(PaddingConfig2d::Explicit(p, p, p, p))
                .init();
            assert!(Window::of(&pool).is_some());
            let (ours, theirs) = (input.clone().require_grad(), input.require_grad());
            let (y, want) = (
                max_pool2d(&pool, ours.clone()),
                pool.forward(theirs.clone()),
            );
            assert_eq!(y.dims(), want.dims(), "window {k}/{s}/{p}");
            assert!(
                gap(want.clone(), y.clone()) < 1e-7,
                "output, window {k}/{s}/{p}"
            );
            // A loss whose gradient differs at every output.
            let weights = Tensor::<4>::from_data(
                TensorData::new(
                    (0..want.shape().num_elements())
                        .map(|i| (i % 7) as f32 - 3.0)
                        .collect(),
                    want.dims(),
                ),
                &device,
            );
            let g = (y * weights.clone()).sum().backward();
            let g_want = (want * weights).sum().backward();
            let (dx, dx_want) = (ours.grad(&g), theirs.grad(&g_want));
            let (dx, dx_want) = (dx.expect("a gradient"), dx_want.expect("burn's gradient"));
            assert!(gap(dx_want, dx) < 1e-7, "gradient, window {k}/{s}/{p}");
        }
    }

    /// Ties (a ReLU's zeros) send each output's gradient to one element of its window,
    /// the first in row-major order, as PyTorch does: none is lost or doubled.
    #[test]
    fn ties_take_the_first_element() {
        let x = tensor(vec![0.0; 16], Shape::new([1, 1, 4, 4]));
        let window = Window {
            k: 3,
            stride: 2,
            padding: 1,
        };
        let y = Flex::max_pool_square(x.clone(), 3, 2, 1);
        let grad = tensor(vec![1.0, 2.0, 3.0, 4.0], Shape::new([1, 1, 2, 2]));
        let dx =
            Flex::max_pool_square_backward(x, y, grad, window.k, window.stride, window.padding);
        let dx = crate::model::kernels::flex_host::values(dx);
        let mut want = vec![0.0; 16];
        // Windows start at rows and columns -1 and 1: their first elements (0,0), (0,1),
        // (1,0), (1,1).
        want[0] = 1.0;
        want[1] = 2.0;
        want[4] = 3.0;
        want[5] = 4.0;
        assert_eq!(dx, want);
    }
}
