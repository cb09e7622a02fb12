//! A linear layer's weights packed once, for products of few rows (one window at a time).
//!
//! At batch one a layer multiplies 10-20 rows by a 512 x 512 weight: a general multiply
//! repacks the whole weight on every call, about as much work as the product itself. Here
//! the weight is laid out once in panels of [`PANEL`] columns, each panel `k` rows deep and
//! contiguous, and an AVX-512 kernel (where the CPU has it; a portable loop elsewhere) runs
//! up to six rows against one panel with its 24 accumulators in registers: per step of the
//! inner loop 4 panel loads and 6 broadcasts feed 24 multiply-adds, enough independent ones
//! to hide their latency. Panels are shared out over the cores when the product is large
//! enough to pay for it.

use burn::nn::Linear;
use rayon::prelude::*;

/// Columns per panel: four AVX-512 registers.
const PANEL: usize = 64;
/// Rows per kernel call, at most.
const ROWS: usize = 6;

/// `y = x W + b` with `W` `[k, n]` in panels.
#[derive(Debug, Clone)]
pub struct PackedLinear {
    k: usize,
    n: usize,
    /// `panels[p][kk][c]` = `W[kk][p * PANEL + c]`, zero past column `n`.
    panels: Vec<f32>,
    bias: Vec<f32>,
}

impl PackedLinear {
    /// From a row-major `[k, n]` weight and an optional bias `[n]`.
    pub fn new(weight: &[f32], k: usize, n: usize, bias: Option<&[f32]>) -> PackedLinear {
        let count = n.div_ceil(PANEL);
        let mut panels = vec![0.0; count * k * PANEL];
        for (p, panel) in panels.chunks_exact_mut(k * PANEL).enumerate() {
            let cols = (n - p * PANEL).min(PANEL);
            for (kk, line) in panel.chunks_exact_mut(PANEL).enumerate() {
                line[..cols].copy_from_slice(&weight[kk * n + p * PANEL..][..cols]);
            }
        }
        PackedLinear {
            k,
            n,
            panels,
            bias: bias.map_or_else(|| vec![0.0; n], <[f32]>::to_vec),
        }
    }

    /// burn's `Linear` (weights `[d_in, d_out]`).
    pub fn from_linear(l: &Linear) -> PackedLinear {
        let [k, n] = l.weight.dims();
        let w = super::inputs::host(l.weight.val());
        let b = l.bias.as_ref().map(|b| super::inputs::host(b.val()));
        PackedLinear::new(&w, k, n, b.as_deref())
    }

    pub fn outputs(&self) -> usize {
        self.n
    }

    /// `x` `[m, k]` row-major to `[m, n]`.
    pub fn forward(&self, x: &[f32]) -> Vec<f32> {
        let mut y = vec![0.0; x.len() / self.k * self.n];
        self.forward_into(x, &mut y);
        y
    }

    /// `forward` into `y` (`[m, n]`, overwritten).
    pub fn forward_into(&self, x: &[f32], y: &mut [f32]) {
        let m = x.len() / self.k;
        let panel_len = self.k * PANEL;
        let count = self.panels.len() / panel_len.max(1);
        let run = |p: usize, out: &mut [f32]| {
            let panel = &self.panels[p * panel_len..][..panel_len];
            let cols = (self.n - p * PANEL).min(PANEL);
            let mut tile = [0.0f32; ROWS * PANEL];
            // Blocks of equal size (10 rows: 5 + 5, not 6 + 4): a small block has too few
            // accumulators to keep the multiply-add units busy.
            let per = m.div_ceil(m.div_ceil(ROWS).max(1)).max(1);
            for (block, rows) in x.chunks(per * self.k).enumerate() {
                let r = rows.len() / self.k;
                kernel(rows, r, self.k, panel, &mut tile);
                for i in 0..r {
                    let dst = &mut out[(block * per + i) * self.n + p * PANEL..][..cols];
                    let bias = &self.bias[p * PANEL..][..cols];
                    for ((d, t), b) in dst.iter_mut().zip(&tile[i * PANEL..]).zip(bias) {
                        *d = t + b;
                    }
                }
            }
        };
        // Below about a million multiply-adds the hand-off costs more than a core gains.
        if m * self.k * self.n < (1 << 20) || count < 2 {
            (0..count).for_each(|p| run(p, y));
        } else {
            let (len, out) = (y.len(), SharedOut(y.as_mut_ptr()));
            (0..count)
                .into_par_iter()
                .for_each(|p| run(p, out.slice(len)));
        }
    }
}

/// The output shared by the panels' tasks: each writes only its own columns.
#[derive(Clone, Copy)]
struct SharedOut(*mut f32);
// SAFETY: tasks write disjoint columns of the buffer, which outlives them.
unsafe impl Send for SharedOut {}
unsafe impl Sync for SharedOut {}

impl SharedOut {
    #[allow(clippy::mut_from_ref)]
    fn slice(&self, len: usize) -> &mut [f32] {
        // SAFETY: see the type; no two tasks touch the same element.
        unsafe { std::slice::from_raw_parts_mut(self.0, len) }
    }
}

/// `tile[i][c] = sum_kk rows[i][kk] * panel[kk][c]` for `r <= ROWS` rows.
fn kernel(rows: &[f32], r: usize, k: usize, panel: &[f32], tile: &mut [f32; ROWS * PANEL]) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx512f") {
        // SAFETY: the CPU has AVX-512F (checked above); the slices hold `r * k` and
        // `k * PANEL` values.
        unsafe { avx512::kernel(rows, r, k, panel, tile) };
        return;
    }
    portable(rows, r, k, panel, tile);
}

fn portable(rows: &[f32], r: usize, k: usize, panel: &[f32], tile: &mut [f32; ROWS * PANEL]) {
    tile.fill(0.0);
    for i in 0..r {
        let acc = &mut tile[i * PANEL..(i + 1) * PANEL];
        for (kk, line) in panel.chunks_exact(PANEL).enumerate() {
            let a = rows[i * k + kk];
            acc.iter_mut().zip(line).for_each(|(c, b)| *c += a * b);
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod avx512 {
    use super::{PANEL, ROWS};
    use std::arch::x86_64::*;

    #[target_feature(enable = "avx512f")]
    pub unsafe fn kernel(
        rows: &[f32],
        r: usize,
        k: usize,
        panel: &[f32],
        tile: &mut [f32; ROWS * PANEL],
    ) {
        match r {
            6 => block::<6>(rows, k, panel, tile),
            5 => block::<5>(rows, k, panel, tile),
            4 => block::<4>(rows, k, panel, tile),
            3 => block::<3>(rows, k, panel, tile),
            2 => block::<2>(rows, k, panel, tile),
            _ => block::<1>(rows, k, panel, tile),
        }
    }

    #[target_feature(enable = "avx512f")]
    #[inline]
    fn block<const R: usize>(
        rows: &[f32],
        k: usize,
        panel: &[f32],
        tile: &mut [f32; ROWS * PANEL],
    ) {
        assert!(rows.len() >= R * k && panel.len() >= k * PANEL);
        let mut acc = [[_mm512_setzero_ps(); 4]; R];
        let (a, b) = (rows.as_ptr(), panel.as_ptr());
        for kk in 0..k {
            // The panel streams from memory at batch one (the weights outgrow the caches):
            // ask for it 16 KiB ahead, past the pages the hardware prefetcher stops at.
            let ahead = b.wrapping_add((kk + 64) * PANEL) as *const i8;
            for line in 0..4 {
                _mm_prefetch::<_MM_HINT_T0>(ahead.wrapping_add(64 * line));
            }
            // SAFETY: kk < k, so the loads stay inside the panel (asserted above).
            let w: [__m512; 4] =
                std::array::from_fn(|v| unsafe { _mm512_loadu_ps(b.add(kk * PANEL + 16 * v)) });
            for (i, acc) in acc.iter_mut().enumerate() {
                // SAFETY: i < R and kk < k.
                let x = _mm512_set1_ps(unsafe { *a.add(i * k + kk) });
                for v in 0..4 {
                    acc[v] = _mm512_fmadd_ps(x, w[v], acc[v]);
                }
            }
        }
        for (i, acc) in acc.iter().enumerate() {
            for (v, acc) in acc.iter().enumerate() {
                // SAFETY: i < R <= ROWS and v < 4, so the store stays inside the tile.
                unsafe { _mm512_storeu_ps(tile.as_mut_ptr().add(i * PANEL + 16 * v), *acc) };
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::SplitMix;

    fn random(n: usize, rng: &mut SplitMix) -> Vec<f32> {
        (0..n).map(|_| rng.uniform(-1.0, 1.0) as f32).collect()
    }

    /// Against the plain triple loop, over row counts that cover every kernel size and
    /// column counts that leave a partial panel.
    #[test]
    fn packed_product_is_the_plain_one() {
        let mut rng = SplitMix(9);
        for (m, k, n) in [
            (1, 7, 5),
            (10, 64, 96),
            (20, 128, 70),
            (17, 33, 200),
            (300, 96, 64),
        ] {
            let (x, w, b) = (
                random(m * k, &mut rng),
                random(k * n, &mut rng),
                random(n, &mut rng),
            );
            let y = PackedLinear::new(&w, k, n, Some(&b)).forward(&x);
            for i in 0..m {
                for j in 0..n {
                    let want: f32 =
                        b[j] + (0..k).map(|kk| x[i * k + kk] * w[kk * n + j]).sum::<f32>();
                    let got = y[i * n + j];
                    assert!(
                        (got - want).abs() < 1e-4,
                        "{m}x{k}x{n} [{i},{j}]: {got} vs {want}"
                    );
                }
            }
        }
    }

    /// The portable loop (what CPUs without AVX-512 run) gives the kernel's tile.
    #[test]
    fn portable_kernel_is_the_fast_one() {
        let mut rng = SplitMix(4);
        let k = 40;
        let (rows, panel) = (random(ROWS * k, &mut rng), random(k * PANEL, &mut rng));
        for r in 1..=ROWS {
            let (mut a, mut b) = ([0.0; ROWS * PANEL], [0.0; ROWS * PANEL]);
            kernel(&rows, r, k, &panel, &mut a);
            portable(&rows, r, k, &panel, &mut b);
            for (x, y) in a[..r * PANEL].iter().zip(&b[..r * PANEL]) {
                assert!((x - y).abs() < 1e-5, "{r} rows: {x} vs {y}");
            }
        }
    }
}
