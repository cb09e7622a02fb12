//! 3x3 convolutions of stride one by Winograd's minimal filtering F(2x2, 3x3) and
//! F(4x4, 3x3) (Lavin and Gray, "Fast Algorithms for Convolutional Neural Networks", 2016),
//! for ResNet-18 in the inference engine and in training: five sixths of a frame's
//! arithmetic is in such convolutions, and they already ran near the cores' peak, so only
//! fewer multiplies could make them faster.
//!
//! Each `m x m` block of outputs comes from the `(m + 2)²` block of input around it as
//! `Y = Aᵀ [(G g Gᵀ) ⊙ (Bᵀ d B)] A`: for m = 2, 16 multiplies instead of 36 (2.25x fewer);
//! for m = 4, 36 instead of 144 (4x). Over channels the elementwise product becomes one
//! matrix product per position ξ of the block, `M_ξ [tiles, cout] = V_ξ [tiles, cin] U_ξ
//! [cin, cout]`, with `U = G g Gᵀ` packed once. m = 2's transforms only add, subtract and
//! halve; m = 4's multiply by small integers and sixths, which leaves the result within
//! ~1e-6 of the direct product's scale. Training's weights' gradient of the same
//! convolutions goes by m = 2's transforms too ([`weight_gradient`]).

use rayon::prelude::*;

use super::packed::PackedLinear;
use super::product::{product, summed_over_threads};
use super::transpose::transpose;

/// The output block's side: F(2x2, 3x3) or F(4x4, 3x3).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Tile {
    Two,
    Four,
}

const BT2: [[f32; 4]; 4] = [
    [1., 0., -1., 0.],
    [0., 1., 1., 0.],
    [0., -1., 1., 0.],
    [0., 1., 0., -1.],
];
const G2: [[f32; 3]; 4] = [
    [1., 0., 0.],
    [0.5, 0.5, 0.5],
    [0.5, -0.5, 0.5],
    [0., 0., 1.],
];
const AT2: [[f32; 4]; 2] = [[1., 1., 1., 0.], [0., 1., -1., -1.]];

const BT4: [[f32; 6]; 6] = [
    [4., 0., -5., 0., 1., 0.],
    [0., -4., -4., 1., 1., 0.],
    [0., 4., -4., -1., 1., 0.],
    [0., -2., -1., 2., 1., 0.],
    [0., 2., -1., -2., 1., 0.],
    [0., 4., 0., -5., 0., 1.],
];
const SIXTH: f32 = 1. / 6.;
const G4: [[f32; 3]; 6] = [
    [0.25, 0., 0.],
    [-SIXTH, -SIXTH, -SIXTH],
    [-SIXTH, SIXTH, -SIXTH],
    [SIXTH / 4., SIXTH / 2., SIXTH],
    [SIXTH / 4., -SIXTH / 2., SIXTH],
    [0., 0., 1.],
];
const AT4: [[f32; 6]; 4] = [
    [1., 1., 1., 1., 1., 0.],
    [0., 1., -1., 2., -2., 0.],
    [0., 1., 1., 4., 4., 0.],
    [0., 1., -1., 8., -8., 1.],
];

/// Whether Winograd's fewer multiplies pay for transforming the weights on the call (as
/// training does) over `frames` maps of `h x w`, `cin` channels in and `cout` out. Maps of
/// one or two tiles (ResNet's last stages on small frames) multiply more in the transformed
/// block, `(m + 2)²` a tile, than the direct product's nine an output; the transform, in
/// scalar f64 against the products' SIMD f32, is weighed eight to one.
pub(crate) fn pays(cin: usize, cout: usize, frames: usize, (h, w): (usize, usize)) -> bool {
    let tile = Tile::for_channels(cin, cout);
    let (side, block) = (tile.out(), tile.block());
    let tiles = frames * h.div_ceil(side) * w.div_ceil(side);
    let transform = 8 * (9 * block + 3 * block * block);
    block * block * tiles + transform < 9 * frames * h * w
}

impl Tile {
    /// F(4x4, 3x3) where its 36 transformed filters stay small (up to 128 channels in and
    /// out: ResNet-18's first two stages); past that a map has few blocks, and weights of
    /// four times the filter's bytes cost more than the multiplies saved.
    fn for_channels(cin: usize, cout: usize) -> Tile {
        if cin * cout <= 128 * 128 {
            Tile::Four
        } else {
            Tile::Two
        }
    }

    /// The output block's side `m`.
    fn out(self) -> usize {
        match self {
            Tile::Two => 2,
            Tile::Four => 4,
        }
    }

    /// The input block's side, `m + 2`.
    fn block(self) -> usize {
        self.out() + 2
    }

    /// `G`'s entry `(row, k)`.
    fn g(self, row: usize, k: usize) -> f32 {
        match self {
            Tile::Two => G2[row][k],
            Tile::Four => G4[row][k],
        }
    }
}

/// A 3x3 convolution, stride one, padding one, on channels-last maps.
pub(crate) struct Winograd {
    cin: usize,
    cout: usize,
    tile: Tile,
    /// `U_ξ` for the positions of the transformed block, `ξ = block row + column`.
    weights: Vec<PackedLinear>,
    bias: Option<Vec<f32>>,
}

/// What one task reuses from call to call.
#[derive(Default)]
struct Scratch {
    /// `V` of the task's tiles, tile by tile: `[tiles][ξ][cin]`, so that a tile's
    /// transform writes one run (and tasks own whole tiles); the products read `V_ξ` with
    /// rows `block² cin` apart.
    v: Vec<f32>,
    /// `M_ξ` one after the other: `[ξ][tiles][cout]`.
    m: Vec<f32>,
    /// A pixel of the padding: `cin` zeros.
    zeros: Vec<f32>,
}

/// A map's input and the residual to add to its output.
struct Map<'a> {
    x: &'a [f32],
    h: usize,
    w: usize,
    residual: Option<&'a [f32]>,
}

impl Winograd {
    /// From weights `[cout, cin, 3, 3]` and an optional bias `[cout]`, in the tile that
    /// suits the channels.
    pub(crate) fn new(weight: &[f32], cin: usize, cout: usize, bias: Option<&[f32]>) -> Winograd {
        Winograd::with_tile(Tile::for_channels(cin, cout), weight, cin, cout, bias)
    }

    fn with_tile(
        tile: Tile,
        weight: &[f32],
        cin: usize,
        cout: usize,
        bias: Option<&[f32]>,
    ) -> Winograd {
        let n = tile.block();
        let gm: Vec<[f64; 3]> = (0..n)
            .map(|r| [0, 1, 2].map(|k| f64::from(tile.g(r, k))))
            .collect();
        let mut u = vec![0f32; n * n * cin * cout];
        let mut left = vec![[0f64; 3]; n];
        // Input channel outermost: the writes of consecutive filters land side by side.
        for i in 0..cin {
            for o in 0..cout {
                let g = &weight[(o * cin + i) * 9..][..9];
                // G g, then (G g) Gᵀ, in f64: as exactly as it can be, in 9n + 3n²
                // multiplies (training transforms the weights on every call).
                for (row, gr) in left.iter_mut().zip(&gm) {
                    *row = [0, 1, 2]
                        .map(|kx| (0..3).map(|ky| gr[ky] * f64::from(g[3 * ky + kx])).sum());
                }
                for (r, row) in left.iter().enumerate() {
                    for (c, gc) in gm.iter().enumerate() {
                        let sum: f64 = (0..3).map(|kx| row[kx] * gc[kx]).sum();
                        u[((r * n + c) * cin + i) * cout + o] = sum as f32;
                    }
                }
            }
        }
        let weights = u
            .chunks_exact(cin * cout)
            .map(|w| PackedLinear::new(w, cin, cout, None))
            .collect();
        Winograd {
            cin,
            cout,
            tile,
            weights,
            bias: bias.map(<[f32]>::to_vec),
        }
    }

    /// `x` `[h, w, cin]` convolved to `[h, w, cout]`, plus `residual` (of the output's
    /// shape) if given, then a ReLU if asked.
    pub(crate) fn forward(
        &self,
        x: &[f32],
        (h, w): (usize, usize),
        residual: Option<&[f32]>,
        relu: bool,
    ) -> Vec<f32> {
        let mut out = vec![0f32; h * w * self.cout];
        let (side, block) = (self.tile.out(), self.tile.block());
        let across = w.div_ceil(side);
        // Tile rows per task: a task's transformed blocks (block² (cin + cout) floats a
        // tile) stay in L2, about 384 KiB. A map of fewer than eight tasks (ResNet's last
        // stages) is one task whose steps are each shared out over the cores, so that each
        // `U_ξ` is read once.
        let per_task = (98_304 / (block * block * (self.cin + self.cout)) / across).max(1);
        let lines = side * per_task * w * self.cout;
        let map = Map { x, h, w, residual };
        if h.div_ceil(side).div_ceil(per_task) >= 8 {
            out.par_chunks_mut(lines)
                .enumerate()
                .for_each_init(Scratch::default, |s, (t, dst)| {
                    self.rows(&map, side * per_task * t, dst, relu, s, false)
                });
        } else {
            self.rows(&map, 0, &mut out, relu, &mut Scratch::default(), true);
        }
        out
    }

    /// The output rows from `top` on that `dst` holds (whole rows, `top` a multiple of the
    /// tile's side), each step shared out over the cores if `parallel`.
    fn rows(
        &self,
        map: &Map,
        top: usize,
        dst: &mut [f32],
        relu: bool,
        s: &mut Scratch,
        parallel: bool,
    ) {
        let (cin, cout, w) = (self.cin, self.cout, map.w);
        let (side, block) = (self.tile.out(), self.tile.block());
        let positions = block * block;
        let across = w.div_ceil(side);
        let tiles = (dst.len() / (w * cout)).div_ceil(side) * across;
        s.v.resize(positions * tiles * cin, 0.0);
        s.m.resize(positions * tiles * cout, 0.0);
        s.zeros.resize(cin, 0.0);

        // V = Bᵀ d B for every tile.
        let zeros = &s.zeros[..];
        let input = |half: &mut Vec<f32>, (t, v): (usize, &mut [f32])| {
            let origin = (top + side * (t / across), side * (t % across));
            self.input_tile(map, origin, zeros, half, v)
        };
        if parallel {
            s.v.par_chunks_exact_mut(positions * cin)
                .enumerate()
                .for_each_init(Vec::new, input);
        } else {
            let mut half = Vec::new();
            s.v.chunks_exact_mut(positions * cin)
                .enumerate()
                .for_each(|tile| input(&mut half, tile));
        }

        // M_ξ = V_ξ U_ξ: a whole map's products go to the cores whole, each reading its
        // `U_ξ` once (shared out column by column instead, ResNet's 14 x 14 maps spent on
        // the hand-offs most of what the second core gained).
        let v = &s.v[..];
        let product = |(xi, (m, weight)): (usize, (&mut [f32], &PackedLinear))| {
            weight.forward_serial(&v[xi * cin..], positions * cin, m)
        };
        if parallel {
            s.m.par_chunks_exact_mut(tiles * cout)
                .zip(&self.weights)
                .enumerate()
                .for_each(product);
        } else {
            s.m.chunks_exact_mut(tiles * cout)
                .zip(&self.weights)
                .enumerate()
                .for_each(product);
        }

        // Y = Aᵀ M A, then the bias, the residual and the ReLU, a tile row at a time.
        let m = &s.m[..];
        let output = |half: &mut Vec<f32>, (r, lines): (usize, &mut [f32])| {
            self.output_row(map, (top, r), (m, tiles), relu, half, lines)
        };
        if parallel {
            dst.par_chunks_mut(side * w * cout)
                .enumerate()
                .for_each_init(Vec::new, output);
        } else {
            let mut half = Vec::new();
            dst.chunks_mut(side * w * cout)
                .enumerate()
                .for_each(|row| output(&mut half, row));
        }
    }

    /// One tile's `V` (`[ξ][cin]`) from the block of `map` whose top left is one pixel up
    /// and left of `(y0, x0)`: along the block's columns, then its rows.
    fn input_tile(
        &self,
        map: &Map,
        (y0, x0): (usize, usize),
        zeros: &[f32],
        half: &mut Vec<f32>,
        v: &mut [f32],
    ) {
        let cin = self.cin;
        let pixel = |a: usize, b: usize| {
            let (y, x) = ((y0 + a).wrapping_sub(1), (x0 + b).wrapping_sub(1));
            if y < map.h && x < map.w {
                &map.x[(y * map.w + x) * cin..][..cin]
            } else {
                zeros
            }
        };
        half.resize(v.len(), 0.0);
        match self.tile {
            Tile::Two => input_axes(&BT2, pixel, half, v),
            Tile::Four => input_axes(&BT4, pixel, half, v),
        }
    }

    /// The output rows that `lines` holds (the tile's side of them, or the rest of the map)
    /// of the task's tile row `r`, from its `M` (of `tiles` tiles); the task's first output
    /// row is `top`.
    fn output_row(
        &self,
        map: &Map,
        (top, r): (usize, usize),
        (m, tiles): (&[f32], usize),
        relu: bool,
        scratch: &mut Vec<f32>,
        lines: &mut [f32],
    ) {
        let (cout, w) = (self.cout, map.w);
        let (side, block) = (self.tile.out(), self.tile.block());
        let across = w.div_ceil(side);
        scratch.resize((block + side) * side * cout, 0.0);
        let (half, full) = scratch.split_at_mut(block * side * cout);
        for k in 0..across {
            let m = |xi: usize| &m[(xi * tiles + r * across + k) * cout..][..cout];
            match self.tile {
                Tile::Two => output_axes(&AT2, m, half, full),
                Tile::Four => output_axes(&AT4, m, half, full),
            }
            for (q, y) in full.chunks_exact(cout).enumerate() {
                let (i, col) = (q / side, side * k + q % side);
                let at = (i * w + col) * cout;
                if col >= w || at >= lines.len() {
                    continue;
                }
                let row = top + side * r + i;
                let res = map
                    .residual
                    .map(|res| &res[(row * w + col) * cout..][..cout]);
                let dst = &mut lines[at..][..cout];
                dst.copy_from_slice(y);
                epilogue(dst, self.bias.as_deref(), res, relu);
            }
        }
    }
}

/// What follows every convolution's product: rows of outputs plus the bias (one per
/// channel), plus the residual (of `y`'s shape), then the ReLU if asked.
pub(crate) fn epilogue(y: &mut [f32], bias: Option<&[f32]>, residual: Option<&[f32]>, relu: bool) {
    if let Some(bias) = bias {
        for row in y.chunks_exact_mut(bias.len()) {
            row.iter_mut().zip(bias).for_each(|(v, b)| *v += b);
        }
    }
    if let Some(residual) = residual {
        y.iter_mut().zip(residual).for_each(|(v, r)| *v += r);
    }
    if relu {
        y.iter_mut().for_each(|v| *v = v.max(0.0));
    }
}

/// `V = Bᵀ d B` of one tile into `v` (`[a][b][c]`, `N²` runs of channels), `pixel(a, b)`
/// the block's channels at row `a`, column `b`; `half` holds the block between the axes.
#[inline(always)]
fn input_axes<'a, const N: usize>(
    bt: &[[f32; N]; N],
    pixel: impl Fn(usize, usize) -> &'a [f32],
    half: &mut [f32],
    v: &mut [f32],
) {
    let c = v.len() / (N * N);
    // Along the columns: half[b][a'] = sum_a Bᵀ[a'][a] d[a][b].
    for (b, out) in half.chunks_exact_mut(N * c).enumerate() {
        combine(bt, std::array::from_fn(|a| pixel(a, b)), out);
    }
    // Along the rows: v[a'][b'] = sum_b Bᵀ[b'][b] half[b][a'].
    for (a, out) in v.chunks_exact_mut(N * c).enumerate() {
        combine(
            bt,
            std::array::from_fn(|b| &half[(b * N + a) * c..][..c]),
            out,
        );
    }
}

/// `Y = Aᵀ M A` of one tile into `full` (`[i][j][c]`, row-major `R x R` runs), `m(ξ)` the
/// tile's `M_ξ`; `half` holds the block between the axes.
#[inline(always)]
fn output_axes<'a, const N: usize, const R: usize>(
    at: &[[f32; N]; R],
    m: impl Fn(usize) -> &'a [f32],
    half: &mut [f32],
    full: &mut [f32],
) {
    let c = full.len() / (R * R);
    // half[b][i] = sum_a Aᵀ[i][a] M[a][b].
    for (b, out) in half.chunks_exact_mut(R * c).enumerate() {
        combine(at, std::array::from_fn(|a| m(a * N + b)), out);
    }
    // full[i][j] = sum_b Aᵀ[j][b] half[b][i].
    for (i, out) in full.chunks_exact_mut(R * c).enumerate() {
        combine(
            at,
            std::array::from_fn(|b| &half[(b * R + i) * c..][..c]),
            out,
        );
    }
}

/// `out[r] = sum_j coeffs[r][j] d[j]`, channel by channel, into the `R` runs of `out`, the
/// zero terms skipped and the others summed in one vectorised pass (a pass per term was
/// a third slower; a pass over all the terms, zeros tested inside, did not vectorise).
fn combine<const N: usize, const R: usize>(
    coeffs: &[[f32; N]; R],
    d: [&[f32]; N],
    out: &mut [f32],
) {
    let c = out.len() / R;
    for (row, o) in coeffs.iter().zip(out.chunks_exact_mut(c)) {
        let mut terms = [(0f32, &[][..]); N];
        let mut n = 0;
        for (&k, d) in row.iter().zip(&d) {
            if k != 0.0 {
                terms[n] = (k, &d[..c]);
                n += 1;
            }
        }
        match terms[..n] {
            [(a, x)] => (0..c).for_each(|i| o[i] = a * x[i]),
            [(a, x), (b, y)] => (0..c).for_each(|i| o[i] = a * x[i] + b * y[i]),
            [(a, x), (b, y), (e, z)] => {
                (0..c).for_each(|i| o[i] = a * x[i] + b * y[i] + e * z[i]);
            }
            [(a, x), (b, y), (e, z), (f, u)] => {
                (0..c).for_each(|i| o[i] = a * x[i] + b * y[i] + e * z[i] + f * u[i]);
            }
            [(a, x), (b, y), (e, z), (f, u), (g, v)] => (0..c).for_each(|i| {
                o[i] = a * x[i] + b * y[i] + e * z[i] + f * u[i] + g * v[i];
            }),
            _ => {
                o.fill(0.0);
                for (k, d) in &terms[..n] {
                    o.iter_mut().zip(*d).for_each(|(o, d)| *o += k * d);
                }
            }
        }
    }
}

/// `A` of F(2x2, 3x3) (`AT2` transposed): a 2-long run of the gradient into its 4-long
/// transform.
const A2: [[f32; 2]; 4] = [[1., 0.], [1., 1.], [1., -1.], [0., -1.]];

/// Bytes of transformed blocks a task holds at once (`V` and `H` of its frames): frames
/// are taken together until their products are this deep, so that ResNet's 14 x 14 maps
/// (49 blocks a frame) do not sum 256 x 256 products of depth 49.
const GRADIENT_GROUP_BYTES: usize = 8 << 20;

/// Whether [`weight_gradient`] takes a 3x3 convolution of `cin` channels in and `cout`
/// out: each task sums 16 `cout x cin` products, at most 4 MB of them (ResNet-18's first
/// three stages; the last, 512 x 512, stays a product of patches).
pub(crate) fn gradient_pays(cin: usize, cout: usize) -> bool {
    cin * cout <= 256 * 256
}

/// The weights' gradient `[cout, cin, 3, 3]` of a 3x3 convolution of stride and padding
/// one over frames `x [frames, cin, h, w]`, given its output's gradient `dy [frames, cout,
/// h, w]` (channels first, as training holds them): `dW = Σ dY ⋆ X`.
///
/// F(2x2, 3x3) run the other way (F(3x3, 2x2) by Lavin and Gray's duality: the filter's
/// 3x3 is the output, a 2x2 block of the gradient the filter): for every 2x2 block of the
/// output, `V = Bᵀ d B` of the 4x4 input block under it (the forward pass's transform) and
/// `H = A h Aᵀ` of the block's gradient; `M_ξ = Σ H_ξᵀ V_ξ` over blocks (16 products as deep
/// as there are blocks), then `dW = Gᵀ M G`. 16 multiplies a block and channel pair where
/// the patches' product takes 36.
pub(crate) fn weight_gradient(
    x: &[f32],
    dy: &[f32],
    channels: (usize, usize),
    size: (usize, usize),
) -> Vec<f32> {
    gradient_in_groups(x, dy, channels, size, GRADIENT_GROUP_BYTES)
}

/// [`weight_gradient`] taking frames together up to `group_bytes` of transformed blocks.
fn gradient_in_groups(
    x: &[f32],
    dy: &[f32],
    (cin, cout): (usize, usize),
    (h, w): (usize, usize),
    group_bytes: usize,
) -> Vec<f32> {
    let plane = h * w;
    let frames = x.len() / (cin * plane).max(1);
    let blocks = h.div_ceil(2) * w.div_ceil(2);
    let group = (group_bytes / (blocks * 16 * (cin + cout) * 4)).clamp(1, frames.max(1));
    let m = summed_over_threads(frames, 16 * cout * cin, |run, m| {
        let mut s = GradientScratch::default();
        s.zeros.resize(cin.max(cout), 0.0);
        for first in run.clone().step_by(group) {
            let n = group.min(run.end - first);
            s.v.resize(n * blocks * 16 * cin, 0.0);
            s.h.resize(n * blocks * 16 * cout, 0.0);
            for f in 0..n {
                let b = first + f;
                s.x.resize(plane * cin, 0.0);
                transpose(&x[b * cin * plane..][..cin * plane], cin, &mut s.x);
                s.dy.resize(plane * cout, 0.0);
                transpose(&dy[b * cout * plane..][..cout * plane], cout, &mut s.dy);
                let v = &mut s.v[f * blocks * 16 * cin..][..blocks * 16 * cin];
                let hh = &mut s.h[f * blocks * 16 * cout..][..blocks * 16 * cout];
                let maps = (&s.x[..], &s.dy[..], &s.zeros[..]);
                frame_blocks(maps, (h, w), (cin, cout), (v, hh), &mut s.half);
            }
            let t = n * blocks;
            for (xi, m) in m.chunks_exact_mut(cout * cin).enumerate() {
                // M_ξ [cout, cin] += H_ξᵀ [cout, blocks] V_ξ [blocks, cin]
                product(
                    (cout, cin, t),
                    (m, cin),
                    true,
                    &s.h[xi * cout..],
                    (1, 16 * cout),
                    &s.v[xi * cin..],
                    (16 * cin, 1),
                );
            }
        }
    });
    filters(&m, (cin, cout))
}

/// What one task of [`weight_gradient`] reuses from group to group.
#[derive(Default)]
struct GradientScratch {
    /// A frame channels last, and its gradient.
    x: Vec<f32>,
    dy: Vec<f32>,
    /// The group's `V` and `H`, block by block: `[blocks][ξ][cin]`, `[blocks][ξ][cout]`.
    v: Vec<f32>,
    h: Vec<f32>,
    /// A block between its two axes.
    half: Vec<f32>,
    /// A pixel of the padding.
    zeros: Vec<f32>,
}

/// Every 2x2 block of one frame (`x [h, w, cin]`, `dy [h, w, cout]`, channels last):
/// its `V` into `v` and its `H` into `hh`, block by block.
fn frame_blocks(
    (x, dy, zeros): (&[f32], &[f32], &[f32]),
    (h, w): (usize, usize),
    (cin, cout): (usize, usize),
    (v, hh): (&mut [f32], &mut [f32]),
    half: &mut Vec<f32>,
) {
    let across = w.div_ceil(2);
    half.resize(16 * cin.max(cout), 0.0);
    let blocks = v
        .chunks_exact_mut(16 * cin)
        .zip(hh.chunks_exact_mut(16 * cout));
    for (k, (v, hh)) in blocks.enumerate() {
        let (y0, x0) = (2 * (k / across), 2 * (k % across));
        let pixel = |a: usize, b: usize| {
            let (y, x_) = ((y0 + a).wrapping_sub(1), (x0 + b).wrapping_sub(1));
            match y < h && x_ < w {
                true => &x[(y * w + x_) * cin..][..cin],
                false => &zeros[..cin],
            }
        };
        input_axes(&BT2, pixel, &mut half[..16 * cin], v);
        let grad = |a: usize, b: usize| {
            let (y, x_) = (y0 + a, x0 + b);
            match y < h && x_ < w {
                true => &dy[(y * w + x_) * cout..][..cout],
                false => &zeros[..cout],
            }
        };
        // Along the columns: half[b][a'] = Σ_a A[a'][a] h[a][b]; then along the rows:
        // H[a'][b'] = Σ_b A[b'][b] half[b][a'].
        let half = &mut half[..8 * cout];
        for (b, out) in half.chunks_exact_mut(4 * cout).enumerate() {
            combine(&A2, [grad(0, b), grad(1, b)], out);
        }
        for (a, out) in hh.chunks_exact_mut(4 * cout).enumerate() {
            let runs = [0, 1].map(|b| &half[(b * 4 + a) * cout..][..cout]);
            combine(&A2, runs, out);
        }
    }
}

/// `dW [cout, cin, 3, 3] = Gᵀ M G` for every channel pair, from `M_ξ` (`[ξ][cout][cin]`),
/// in f64.
fn filters(m: &[f32], (cin, cout): (usize, usize)) -> Vec<f32> {
    let pairs = cin * cout;
    let mut dw = vec![0f32; pairs * 9];
    for (pair, filter) in dw.chunks_exact_mut(9).enumerate() {
        let at = |a: usize, b: usize| f64::from(m[(a * 4 + b) * pairs + pair]);
        for (t, out) in filter.iter_mut().enumerate() {
            let (j, k) = (t / 3, t % 3);
            let mut sum = 0f64;
            for (a, ga) in G2.iter().enumerate() {
                for (b, gb) in G2.iter().enumerate() {
                    let coeff = f64::from(ga[j]) * f64::from(gb[k]);
                    if coeff != 0.0 {
                        sum += coeff * at(a, b);
                    }
                }
            }
            *out = sum as f32;
        }
    }
    dw
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `n` values in [-1, 1) from a linear congruential generator at `state`.
    fn uniform(state: &mut u64, n: usize) -> Vec<f32> {
        (0..n)
            .map(|_| {
                *state = state
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                ((*state >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
            })
            .collect()
    }

    /// The direct convolution, one multiply-add at a time.
    fn direct(
        x: &[f32],
        (h, w): (usize, usize),
        weight: &[f32],
        cin: usize,
        cout: usize,
    ) -> Vec<f32> {
        let mut y = vec![0f32; h * w * cout];
        for oy in 0..h {
            for ox in 0..w {
                for o in 0..cout {
                    let mut sum = 0f64;
                    for ky in 0..3 {
                        for kx in 0..3 {
                            let (iy, ix) = ((oy + ky).wrapping_sub(1), (ox + kx).wrapping_sub(1));
                            if iy >= h || ix >= w {
                                continue;
                            }
                            for i in 0..cin {
                                let g = weight[((o * cin + i) * 3 + ky) * 3 + kx];
                                sum += f64::from(g) * f64::from(x[(iy * w + ix) * cin + i]);
                            }
                        }
                    }
                    y[(oy * w + ox) * cout + o] = sum as f32;
                }
            }
        }
        y
    }

    /// Equal to the direct convolution, in both tiles, on maps of odd and even sides,
    /// large enough to be split into tasks and small enough to be one, with a bias, a
    /// residual and the ReLU: within rounding (m = 2) and 1e-5 of the output's scale (m =
    /// 4, whose transforms multiply by 8 and by sixths).
    #[test]
    fn equals_the_direct_convolution() {
        let mut state = 7u64;
        let mut random = |n: usize| uniform(&mut state, n);
        for (h, w, cin, cout) in [
            (5, 7, 3, 5),
            (6, 4, 8, 16),
            (33, 18, 16, 24),
            (1, 1, 4, 4),
            (69, 63, 32, 32),
            (14, 14, 64, 48),
        ] {
            let x = random(h * w * cin);
            let weight = random(cout * cin * 9);
            let bias = random(cout);
            let residual = random(h * w * cout);
            let plain = direct(&x, (h, w), &weight, cin, cout);
            let scale = plain.iter().fold(1f32, |m, v| m.max(v.abs()));
            for (tile, tolerance) in [(Tile::Two, 1e-6), (Tile::Four, 1e-5)] {
                let conv = Winograd::with_tile(tile, &weight, cin, cout, Some(&bias));
                for (res, relu) in [(None, false), (Some(&residual[..]), true)] {
                    let ours = conv.forward(&x, (h, w), res, relu);
                    assert_eq!(ours.len(), plain.len());
                    let worst =
                        ours.iter()
                            .zip(&plain)
                            .enumerate()
                            .fold(0f32, |m, (p, (&a, &b))| {
                                let z = b + bias[p % cout] + res.map_or(0.0, |r| r[p]);
                                let want = if relu { z.max(0.0) } else { z };
                                m.max((a - want).abs())
                            });
                    assert!(
                        worst <= tolerance * scale,
                        "{tile:?} {h}x{w}x{cin}->{cout}: {worst} of {scale}"
                    );
                }
            }
        }
    }

    /// The weights' gradient by blocks equals the sum written out (in f64), over frames of
    /// odd and even sides, one frame and several, and groups of frames split between tasks.
    #[test]
    fn weight_gradient_is_the_direct_sum() {
        let mut state = 11u64;
        let mut random = |n: usize| uniform(&mut state, n);
        for (frames, h, w, cin, cout) in [
            (1, 5, 7, 3, 5),
            (3, 6, 4, 8, 16),
            (5, 1, 1, 4, 4),
            (4, 15, 14, 16, 24),
        ] {
            let plane = h * w;
            let x = random(frames * cin * plane);
            let dy = random(frames * cout * plane);
            let mut want = vec![0f64; cout * cin * 9];
            for f in 0..frames {
                for o in 0..cout {
                    for i in 0..cin {
                        for t in 0..9 {
                            let (ky, kx) = (t / 3, t % 3);
                            let mut sum = 0f64;
                            for oy in 0..h {
                                for ox in 0..w {
                                    let (iy, ix) =
                                        ((oy + ky).wrapping_sub(1), (ox + kx).wrapping_sub(1));
                                    if iy < h && ix < w {
                                        let g = dy[(f * cout + o) * plane + oy * w + ox];
                                        let v = x[(f * cin + i) * plane + iy * w + ix];
                                        sum += f64::from(g) * f64::from(v);
                                    }
                                }
                            }
                            want[(o * cin + i) * 9 + t] += sum;
                        }
                    }
                }
            }
            let scale = want.iter().fold(1f64, |m, v| m.max(v.abs()));
            // Every frame a group of its own, and the default (all of them here).
            for bytes in [1, GRADIENT_GROUP_BYTES] {
                let ours = gradient_in_groups(&x, &dy, (cin, cout), (h, w), bytes);
                let worst = ours
                    .iter()
                    .zip(&want)
                    .fold(0f64, |m, (&a, &b)| m.max((f64::from(a) - b).abs()));
                assert!(
                    worst <= 1e-6 * scale,
                    "{frames} x {h}x{w}x{cin}->{cout} in groups of {bytes} B: {worst} of {scale}"
                );
            }
        }
    }
}
