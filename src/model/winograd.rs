//! 3x3 convolutions of stride one by Winograd's minimal filtering F(2x2, 3x3) (Lavin and
//! Gray, "Fast Algorithms for Convolutional Neural Networks", 2016), for the inference
//! frame: ResNet-18 spends five sixths of a frame's arithmetic in such convolutions, and
//! already ran them near the cores' peak, so only fewer multiplies could make the frame
//! faster.
//!
//! Each 2x2 block of outputs comes from the 4x4 block of input around it as
//! `Y = Aᵀ [(G g Gᵀ) ⊙ (Bᵀ d B)] A`: 16 multiplies instead of 36, 2.25x fewer. Over channels
//! the elementwise product becomes 16 matrix products, one per position ξ of the 4x4 block,
//! `M_ξ [tiles, cout] = V_ξ [tiles, cin] U_ξ [cin, cout]`, with `U = G g Gᵀ` packed once.
//! The transforms only add, subtract and halve, so the result differs from the direct
//! product by rounding alone.

use rayon::prelude::*;

use super::packed::PackedLinear;

/// A 3x3 convolution, stride one, padding one, on channels-last maps.
pub(super) struct Winograd {
    cin: usize,
    cout: usize,
    /// `U_ξ` for the 16 positions of the transformed block, row-major `ξ = 4 row + column`.
    weights: Vec<PackedLinear>,
    bias: Vec<f32>,
}

/// What one task reuses from tile to tile.
#[derive(Default)]
struct Scratch {
    /// `V_ξ` of the task's tiles: `[16][tiles][cin]`.
    v: Vec<f32>,
    /// `M_ξ`: `[16][tiles][cout]`.
    m: Vec<f32>,
    /// One tile's block between the two axes of a transform.
    half: Vec<f32>,
    /// One tile's block after both.
    full: Vec<f32>,
}

impl Winograd {
    /// From weights `[cout, cin, 3, 3]` and a bias `[cout]`.
    pub(super) fn new(weight: &[f32], cin: usize, cout: usize, bias: &[f32]) -> Winograd {
        let mut u = vec![0f32; 16 * cin * cout];
        // Input channel outermost: the 16 writes of consecutive filters land side by side.
        for i in 0..cin {
            for o in 0..cout {
                let g = &weight[(o * cin + i) * 9..][..9];
                // G g, then (G g) Gᵀ: G's rows are (1, 0, 0), (1, 1, 1)/2, (1, -1, 1)/2, (0, 0, 1).
                let gg: [[f32; 3]; 4] =
                    filter_axis([0, 1, 2].map(|ky| [g[3 * ky], g[3 * ky + 1], g[3 * ky + 2]]));
                for (r, row) in gg.iter().enumerate() {
                    for (c, v) in filter_axis([[row[0]], [row[1]], [row[2]]])
                        .iter()
                        .enumerate()
                    {
                        u[((r * 4 + c) * cin + i) * cout + o] = v[0];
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
            weights,
            bias: bias.to_vec(),
        }
    }

    /// `x` `[h, w, cin]` convolved to `[h, w, cout]`, plus `residual` (of the output's
    /// shape) if given, then a ReLU if asked.
    pub(super) fn forward(
        &self,
        x: &[f32],
        (h, w): (usize, usize),
        residual: Option<&[f32]>,
        relu: bool,
    ) -> Vec<f32> {
        let mut out = vec![0f32; h * w * self.cout];
        let tiles_across = w.div_ceil(2);
        // Tile rows per task: a task's transformed blocks (16 (cin + cout) floats a tile)
        // stay in L2, about 384 KiB. A map of fewer than eight tasks (ResNet's last two
        // stages, 7 and 4 tile rows) is one task whose products the multiply itself splits
        // over the cores, so that each `U_ξ` is read once.
        let per_task = (6144 / (self.cin + self.cout) / tiles_across).max(1);
        let lines = 2 * per_task * w * self.cout;
        let run = |task: usize, dst: &mut [f32], scratch: &mut Scratch| {
            self.rows(x, (h, w), 2 * per_task * task, dst, residual, relu, scratch)
        };
        if h.div_ceil(2).div_ceil(per_task) >= 8 {
            out.par_chunks_mut(lines)
                .enumerate()
                .for_each_init(Scratch::default, |s, (t, dst)| run(t, dst, s));
        } else {
            run(0, &mut out, &mut Scratch::default());
        }
        out
    }

    /// The output rows from `top` on that `dst` holds (whole rows, an even `top`).
    #[allow(clippy::too_many_arguments)]
    fn rows(
        &self,
        x: &[f32],
        (h, w): (usize, usize),
        top: usize,
        dst: &mut [f32],
        residual: Option<&[f32]>,
        relu: bool,
        s: &mut Scratch,
    ) {
        let (cin, cout) = (self.cin, self.cout);
        let out_rows = dst.len() / (w * cout);
        let across = w.div_ceil(2);
        let tiles = out_rows.div_ceil(2) * across;
        s.v.resize(16 * tiles * cin, 0.0);
        s.m.resize(16 * tiles * cout, 0.0);
        s.half.resize(16 * cin.max(cout), 0.0);
        s.full.resize(16 * cin.max(cout), 0.0);
        let zeros = vec![0f32; cin];

        // V = Bᵀ d B for every tile: along the block's columns, then its rows.
        let mut planes: Vec<&mut [f32]> = s.v.chunks_exact_mut(tiles * cin).collect();
        for t in 0..tiles {
            let (y0, x0) = (top + 2 * (t / across), 2 * (t % across));
            let pixel = |a: usize, b: usize| {
                let (y, xx) = ((y0 + a).wrapping_sub(1), (x0 + b).wrapping_sub(1));
                if y < h && xx < w {
                    &x[(y * w + xx) * cin..][..cin]
                } else {
                    &zeros[..]
                }
            };
            let half = &mut s.half[..16 * cin];
            for (b, out) in half.chunks_exact_mut(4 * cin).enumerate() {
                input_axis([0, 1, 2, 3].map(|a| pixel(a, b)), out);
            }
            let full = &mut s.full[..16 * cin];
            for (a, out) in full.chunks_exact_mut(4 * cin).enumerate() {
                input_axis([0, 1, 2, 3].map(|b| &half[(b * 4 + a) * cin..][..cin]), out);
            }
            for (plane, v) in planes.iter_mut().zip(full.chunks_exact(cin)) {
                plane[t * cin..][..cin].copy_from_slice(v);
            }
        }

        for (xi, weight) in self.weights.iter().enumerate() {
            let v = &s.v[xi * tiles * cin..][..tiles * cin];
            weight.forward_into(v, &mut s.m[xi * tiles * cout..][..tiles * cout]);
        }

        // Y = Aᵀ M A, then the bias, the residual and the ReLU, into the rows of `dst`.
        for t in 0..tiles {
            let (ty, x0) = (2 * (t / across), 2 * (t % across));
            let m = |xi: usize| &s.m[(xi * tiles + t) * cout..][..cout];
            let half = &mut s.half[..8 * cout];
            for (b, out) in half.chunks_exact_mut(2 * cout).enumerate() {
                output_axis([0, 1, 2, 3].map(|a| m(a * 4 + b)), out);
            }
            let full = &mut s.full[..4 * cout];
            for (i, out) in full.chunks_exact_mut(2 * cout).enumerate() {
                output_axis(
                    [0, 1, 2, 3].map(|b| &half[(b * 2 + i) * cout..][..cout]),
                    out,
                );
            }
            for (k, y) in full.chunks_exact(cout).enumerate() {
                let (row, col) = (ty + k / 2, x0 + k % 2);
                if row >= out_rows || col >= w {
                    continue;
                }
                let at = (row * w + col) * cout;
                let res = residual.map(|r| &r[top * w * cout + at..][..cout]);
                let dst = &mut dst[at..][..cout];
                for (o, (d, (v, b))) in dst.iter_mut().zip(y.iter().zip(&self.bias)).enumerate() {
                    let z = v + b + res.map_or(0.0, |r| r[o]);
                    *d = if relu { z.max(0.0) } else { z };
                }
            }
        }
    }
}

/// `G` along one axis of the 3x3 filter: four outputs from three inputs, each an array of
/// `N` values transformed alike.
fn filter_axis<const N: usize>(g: [[f32; N]; 3]) -> [[f32; N]; 4] {
    let [a, b, c] = g;
    let mut out = [[0f32; N]; 4];
    for n in 0..N {
        out[0][n] = a[n];
        out[1][n] = (a[n] + b[n] + c[n]) / 2.0;
        out[2][n] = (a[n] - b[n] + c[n]) / 2.0;
        out[3][n] = c[n];
    }
    out
}

/// `Bᵀ` along one axis of a 4x4 block, channel by channel: `(d0 - d2, d1 + d2, d2 - d1,
/// d1 - d3)` into the four quarters of `out`.
fn input_axis(d: [&[f32]; 4], out: &mut [f32]) {
    let n = out.len() / 4;
    let (o0, rest) = out.split_at_mut(n);
    let (o1, rest) = rest.split_at_mut(n);
    let (o2, o3) = rest.split_at_mut(n);
    let [d0, d1, d2, d3] = d.map(|s| &s[..n]);
    for c in 0..n {
        o0[c] = d0[c] - d2[c];
        o1[c] = d1[c] + d2[c];
        o2[c] = d2[c] - d1[c];
        o3[c] = d1[c] - d3[c];
    }
}

/// `Aᵀ` along one axis: `(m0 + m1 + m2, m1 - m2 - m3)` into the two halves of `out`.
fn output_axis(m: [&[f32]; 4], out: &mut [f32]) {
    let n = out.len() / 2;
    let (o0, o1) = out.split_at_mut(n);
    let [m0, m1, m2, m3] = m.map(|s| &s[..n]);
    for c in 0..n {
        o0[c] = m0[c] + m1[c] + m2[c];
        o1[c] = m1[c] - m2[c] - m3[c];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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

    /// Equal to the direct convolution on maps of odd and even sides, large enough to be
    /// split into tasks and small enough to be one, with a bias, a residual and the ReLU.
    #[test]
    fn equals_the_direct_convolution() {
        let mut state = 7u64;
        let mut random = |n: usize| -> Vec<f32> {
            (0..n)
                .map(|_| {
                    state = state
                        .wrapping_mul(6364136223846793005)
                        .wrapping_add(1442695040888963407);
                    ((state >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
                })
                .collect()
        };
        for (h, w, cin, cout) in [
            (5, 7, 3, 5),
            (6, 4, 8, 16),
            (33, 18, 16, 24),
            (1, 1, 4, 4),
            (69, 63, 32, 32),
        ] {
            let x = random(h * w * cin);
            let weight = random(cout * cin * 9);
            let bias = random(cout);
            let residual = random(h * w * cout);
            let conv = Winograd::new(&weight, cin, cout, &bias);
            let plain = direct(&x, (h, w), &weight, cin, cout);
            for (res, relu) in [(None, false), (Some(&residual[..]), true)] {
                let ours = conv.forward(&x, (h, w), res, relu);
                assert_eq!(ours.len(), plain.len());
                for (p, (&a, &b)) in ours.iter().zip(&plain).enumerate() {
                    let o = p % cout;
                    let z = b + bias[o] + res.map_or(0.0, |r| r[p]);
                    let want = if relu { z.max(0.0) } else { z };
                    assert!(
                        (a - want).abs() <= 1e-5 * (1.0 + want.abs()),
                        "{h}x{w}x{cin}->{cout} at {p}: {a} vs {want}"
                    );
                }
            }
        }
    }
}
