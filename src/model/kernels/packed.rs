//! A linear layer's weights packed once, for products of few rows (one window at a time).
//!
//! At batch one a layer multiplies 10-72 rows by a 512 x 512 weight: a general multiply
//! repacks the whole weight on every call, about as much work as the product itself. Here
//! the weight is laid out once in panels of a few columns, each panel `k` lines deep and
//! contiguous, and a kernel runs a block of rows against one panel with its accumulators
//! in registers, enough independent multiply-adds to hide their latency. The panels' shape
//! is the CPU's and the rows': with AVX-512, a layer for one window's tokens has panels of
//! 16 columns (one register) that up to 24 rows pass over at once, so each line of weights
//! is loaded once; a layer for many rows (a convolution's positions) has panels of 64
//! columns (4 registers) taken 6 rows at a time. With AVX2 and FMA but not AVX-512 (most
//! robot PCs: Intel client cores, AMD before Zen 4: 16 registers of 8 lanes), 16 columns
//! (2 registers) and 6 rows; a portable loop serves the rest. One window's products are
//! shared out over the inference step's [`Team`], a convolution's over rayon's pool.

use burn::nn::Linear;
use rayon::prelude::*;

use super::team::Team;

/// Columns per panel of a layer for few rows, and always with AVX2: one AVX-512 register,
/// two AVX2 ones; a panel's line is one cache line.
const WIDTH: usize = 16;
/// Columns per panel of an AVX-512 layer for many rows (four registers).
const WIDE: usize = 64;
/// Rows per kernel call in 16-column panels with AVX-512, at most.
const ROWS: usize = 24;
/// Rows per kernel call otherwise, at most.
const FEW_ROWS: usize = 6;
/// Floats in a kernel's tile (24 rows of 16, or 6 of 64).
const TILE: usize = ROWS * WIDTH;
/// Panels per part of a team call: a stretch of weights one core streams in order.
const CHUNK: usize = 4;
/// Panel lines per pass over the rows, at most.
const DEPTH: usize = 768;
/// How far ahead (in floats: 16 KiB) a call reading its panel from memory asks for it,
/// past the pages the hardware prefetcher stops at.
const AHEAD: usize = 4096;

/// `y = x W + b` with `W` `[k, n]` in panels.
#[derive(Debug, Clone)]
pub struct PackedLinear {
    k: usize,
    n: usize,
    /// Which kernel runs.
    isa: Isa,
    /// Columns per panel, and rows per kernel call at most.
    width: usize,
    rows: usize,
    /// `panels[p][kk][c]` = `W[kk][p * width + c]`, zero past column `n`; in cache lines,
    /// so that no load straddles two of them.
    panels: Vec<CacheLine>,
    bias: Vec<f32>,
    /// Applied to each output as it is stored.
    activation: Activation,
}

/// What a layer applies to its outputs as they are stored (fused, so that the core that
/// computed a panel's outputs also finishes them).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Activation {
    Identity,
    /// GELU, exact (with `erf`) or tanh-approximated.
    Gelu {
        approximate: bool,
    },
}

impl Activation {
    #[inline]
    fn apply(self, v: f32) -> f32 {
        match self {
            Activation::Identity => v,
            Activation::Gelu { approximate: false } => {
                0.5 * v * (1.0 + libm::erff(v * std::f32::consts::FRAC_1_SQRT_2))
            }
            Activation::Gelu { approximate: true } => {
                let c = (2.0 / std::f32::consts::PI).sqrt();
                0.5 * v * (1.0 + (c * (v + 0.044715 * v * v * v)).tanh())
            }
        }
    }
}

impl PackedLinear {
    /// From a row-major `[k, n]` weight and an optional bias `[n]`, for products of many
    /// rows (a convolution's positions).
    pub fn new(weight: &[f32], k: usize, n: usize, bias: Option<&[f32]>) -> PackedLinear {
        PackedLinear::for_isa(Isa::best(), Shape::Many, weight, k, n, bias)
    }

    /// As `new`, for products of at most a few dozen rows (one window's tokens).
    pub fn for_few_rows(weight: &[f32], k: usize, n: usize, bias: Option<&[f32]>) -> Self {
        PackedLinear::for_isa(Isa::best(), Shape::Few, weight, k, n, bias)
    }

    fn for_isa(
        isa: Isa,
        shape: Shape,
        weight: &[f32],
        k: usize,
        n: usize,
        bias: Option<&[f32]>,
    ) -> Self {
        // With AVX-512, up to 24 rows take one pass over a 16-column panel (each line of
        // it loaded once for all of them); many rows go 6 at a time through 64 columns,
        // a quarter of the calls (the convolutions' products: 4 more panels of a few KB
        // each cost a frame 25 -> 33 ms).
        let (width, rows) = match (isa, shape) {
            (Isa::Avx512, Shape::Few) => (WIDTH, ROWS),
            (Isa::Avx512, Shape::Many) => (WIDE, FEW_ROWS),
            _ => (WIDTH, FEW_ROWS),
        };
        let count = n.div_ceil(width);
        let mut panels = vec![CacheLine([0.0; LINE]); count * k * width / LINE];
        for (p, panel) in floats_mut(&mut panels)
            .chunks_exact_mut(k * width)
            .enumerate()
        {
            let cols = (n - p * width).min(width);
            for (kk, line) in panel.chunks_exact_mut(width).enumerate() {
                line[..cols].copy_from_slice(&weight[kk * n + p * width..][..cols]);
            }
        }
        PackedLinear {
            k,
            n,
            isa,
            width,
            rows,
            panels,
            bias: bias.map_or_else(|| vec![0.0; n], <[f32]>::to_vec),
            activation: Activation::Identity,
        }
    }

    /// The same layer with `activation` applied to its outputs.
    pub fn then(self, activation: Activation) -> PackedLinear {
        PackedLinear { activation, ..self }
    }

    /// burn's `Linear` (weights `[d_in, d_out]`).
    pub fn from_linear(l: &Linear) -> PackedLinear {
        PackedLinear::side_by_side(&[l])
    }

    /// burn `Linear`s of the same input, their outputs side by side in one layer (one
    /// product instead of several: attention's queries, keys and values).
    pub fn side_by_side(layers: &[&Linear]) -> PackedLinear {
        let k = layers.first().map_or(0, |l| l.weight.dims()[0]);
        let n: usize = layers.iter().map(|l| l.weight.dims()[1]).sum();
        let (mut w, mut b) = (vec![0.0; k * n], vec![0.0; n]);
        let mut first = 0;
        for l in layers {
            let cols = l.weight.dims()[1];
            let lw = super::host::host(l.weight.val());
            for (row, src) in w.chunks_exact_mut(n).zip(lw.chunks_exact(cols)) {
                row[first..first + cols].copy_from_slice(src);
            }
            if let Some(lb) = &l.bias {
                b[first..first + cols].copy_from_slice(&super::host::host(lb.val()));
            }
            first += cols;
        }
        PackedLinear::for_few_rows(&w, k, n, Some(&b))
    }

    pub fn outputs(&self) -> usize {
        self.n
    }

    /// `x` `[m, k]` row-major to `[m, n]`, the panels shared out over the [`Team`].
    pub fn forward(&self, x: &[f32]) -> Vec<f32> {
        PackedLinear::forward_many(&[(self, x)])
            .pop()
            .unwrap_or_default()
    }

    /// Several layers' products at once, each of its own rows (`[m, k]`, row-major): every
    /// panel of every product is one part of a single [`Team`] call, so the cores stream
    /// weights from one product into the next without waiting for each other at the end
    /// of each (the encoders of one step, side by side).
    pub fn forward_many(jobs: &[(&PackedLinear, &[f32])]) -> Vec<Vec<f32>> {
        let mut outs: Vec<Vec<f32>> = jobs
            .iter()
            .map(|(l, x)| vec![0.0; x.len() / l.k.max(1) * l.n])
            .collect();
        let mut firsts = Vec::with_capacity(jobs.len());
        let mut parts = 0;
        for (l, _) in jobs {
            firsts.push(parts);
            parts += l.panel_count().div_ceil(CHUNK);
        }
        let shared: Vec<SharedOut> = outs.iter_mut().map(|y| SharedOut::new(y)).collect();
        Team::get().for_each(parts, &|part| {
            let j = firsts.partition_point(|&f| f <= part) - 1;
            let (l, x) = jobs[j];
            let first = (part - firsts[j]) * CHUNK;
            for p in first..(first + CHUNK).min(l.panel_count()) {
                l.panel(p, (x, l.k), x.len() / l.k.max(1), &shared[j]);
            }
        });
        outs
    }

    /// `forward` into `y` (`[m, n]`, overwritten), the columns shared out over rayon's
    /// pool when the product is large enough to gain from it (for callers on the pool).
    pub fn forward_into(&self, x: &[f32], y: &mut [f32]) {
        let m = x.len() / self.k;
        // Below about a million multiply-adds the hand-off costs more than a core gains.
        self.product((x, self.k), m, y, m * self.k * self.n >= (1 << 20));
    }

    /// `forward_into` on this thread alone, for callers that share out whole products, with
    /// `x`'s rows `ldx` apart (`y`'s rows, as many as it holds, are packed).
    pub fn forward_serial(&self, x: &[f32], ldx: usize, y: &mut [f32]) {
        self.product((x, ldx), y.len() / self.n, y, false);
    }

    fn panel_count(&self) -> usize {
        self.n.div_ceil(self.width)
    }

    /// `m` rows of `x` (`ldx` apart) into `y`, panel by panel.
    fn product(&self, x: (&[f32], usize), m: usize, y: &mut [f32], parallel: bool) {
        let count = self.panel_count();
        let out = SharedOut::new(y);
        if !parallel || count < 2 {
            (0..count).for_each(|p| self.panel(p, x, m, &out));
        } else {
            (0..count)
                .into_par_iter()
                .for_each(|p| self.panel(p, x, m, &out));
        }
    }

    /// Panel `p`'s columns of `m` rows of `x` (`ldx` apart) into `out` (`[m, n]`): only
    /// those columns are touched, so the panels of one output may run side by side.
    fn panel(&self, p: usize, (x, ldx): (&[f32], usize), m: usize, out: &SharedOut) {
        let width = self.width;
        let panel_len = self.k * width;
        let all = floats(&self.panels);
        // Blocks of sizes at most one apart (72 rows: 3 x 24; AVX2's 49: 6 x 4 + 5 x 5,
        // not 6 x 8 + 1): a small block has too few accumulators to keep the multiply-add
        // units busy.
        // Blocks of sizes at most one apart (72 rows: 3 x 24; 49 in blocks of 6: 6 x 4 +
        // 5 x 5, not 6 x 8 + 1): a small block has too few accumulators to keep the
        // multiply-add units busy.
        let blocks = m.div_ceil(self.rows);
        let start = |b: usize| b * m / blocks.max(1);
        // Deep products (ResNet's 3x3 convolutions: 576-4608) go in equal slices of at
        // most DEPTH lines, so a slice of the panel and of the rows stay in L2 while every
        // block of rows passes over them.
        let slices = self.k.div_ceil(DEPTH).max(1);
        let depth = self.k.div_ceil(slices);
        // What a call asks the cache for while it runs, one line of panel per line it
        // reads (`slice` starting at float `at` of the panels). The first block of rows
        // reads its slice from memory, faster than one core's share of the memory gives
        // it, and asks for it 16 KiB ahead; the later blocks read it again from the cache
        // and would leave the memory idle, so they share out the stretch the next call
        // reads (the next slice of this panel or the next panel: they lie right after it),
        // and that call's first block finds it in the cache.
        let ahead = |b: usize, at: usize, slice: &[f32]| -> &[f32] {
            if b == 0 {
                let from = (at + AHEAD).min(all.len());
                return &all[from..(at + slice.len() + AHEAD).min(all.len())];
            }
            let share = (slice.len() / width).div_ceil(blocks - 1) * width;
            let from = (at + slice.len() + (b - 1) * share).min(all.len());
            &all[from..(from + share).min(all.len())]
        };
        let call = |b: usize, first: usize, at: usize, slice| Call {
            a: &x[start(b) * ldx + first..],
            lda: ldx,
            rows: start(b + 1) - start(b),
            panel: slice,
            ahead: ahead(b, at, slice),
            accumulate: first > 0,
        };
        let panel = &all[p * panel_len..][..panel_len];
        let cols = (self.n - p * width).min(width);
        let bias = &self.bias[p * width..][..cols];
        let store = |b: usize, tile: &[f32]| {
            for (i, line) in (start(b)..start(b + 1)).zip(tile.chunks_exact(width)) {
                // SAFETY: panel p's columns of row i, which no other panel writes.
                let dst = unsafe { out.range(i * self.n + p * width, cols) };
                for ((d, t), b) in dst.iter_mut().zip(line).zip(bias) {
                    *d = t + b;
                }
                if self.activation != Activation::Identity {
                    dst.iter_mut().for_each(|d| *d = self.activation.apply(*d));
                }
            }
        };
        if slices == 1 {
            // One pass over the depth: each block's tile is stored as soon as it is
            // done, from the stack (small products, the Winograd ones of 14 rows,
            // spent a fifth of their time allocating a heap tile per panel).
            let mut tile = [0f32; TILE];
            for b in 0..blocks {
                self.kernel(&call(b, 0, p * panel_len, panel), &mut tile);
                store(b, &tile);
            }
            return;
        }
        let mut tiles = vec![0.0f32; blocks * TILE];
        for first in (0..self.k).step_by(depth) {
            let lines = depth.min(self.k - first);
            let slice = &panel[first * width..(first + lines) * width];
            for (b, tile) in tiles.chunks_exact_mut(TILE).enumerate() {
                let at = p * panel_len + first * width;
                self.kernel(&call(b, first, at, slice), tile);
            }
        }
        for (b, tile) in tiles.chunks_exact(TILE).enumerate() {
            store(b, tile);
        }
    }
}

/// Floats per cache line.
const LINE: usize = 16;

/// 64 bytes, aligned as the cache's lines are.
#[derive(Debug, Clone, Copy)]
#[repr(C, align(64))]
struct CacheLine([f32; LINE]);

fn floats(lines: &[CacheLine]) -> &[f32] {
    // SAFETY: a CacheLine is 16 f32s with no padding (64 bytes, aligned to 64).
    unsafe { std::slice::from_raw_parts(lines.as_ptr().cast(), lines.len() * LINE) }
}

fn floats_mut(lines: &mut [CacheLine]) -> &mut [f32] {
    // SAFETY: as `floats`; the borrow is exclusive.
    unsafe { std::slice::from_raw_parts_mut(lines.as_mut_ptr().cast(), lines.len() * LINE) }
}

/// An output shared by parallel tasks, each of which writes only its own elements of it:
/// a task borrows just the stretches it writes ([`range`](Self::range)), never the whole
/// buffer, so no two live `&mut` overlap.
#[derive(Clone, Copy)]
pub(crate) struct SharedOut<'a> {
    at: *mut f32,
    len: usize,
    buffer: std::marker::PhantomData<&'a mut [f32]>,
}
// SAFETY: tasks borrow disjoint stretches of the buffer, which outlives them ('a).
unsafe impl Send for SharedOut<'_> {}
unsafe impl Sync for SharedOut<'_> {}

impl<'a> SharedOut<'a> {
    pub(crate) fn new(y: &'a mut [f32]) -> SharedOut<'a> {
        SharedOut {
            at: y.as_mut_ptr(),
            len: y.len(),
            buffer: std::marker::PhantomData,
        }
    }

    /// Elements `start..start + len` (panics past the end).
    ///
    /// # Safety
    /// While the slice lives, no other task may touch those elements.
    #[allow(clippy::mut_from_ref)]
    pub(crate) unsafe fn range(&self, start: usize, len: usize) -> &mut [f32] {
        assert!(
            start.checked_add(len).is_some_and(|end| end <= self.len),
            "{start}+{len} past an output of {}",
            self.len
        );
        // SAFETY: in bounds (checked above); the caller keeps the stretch to itself.
        unsafe { std::slice::from_raw_parts_mut(self.at.add(start), len) }
    }
}

/// One kernel call: `rows` rows of `a` (`lda` apart), each against every line of `panel`.
struct Call<'a> {
    a: &'a [f32],
    lda: usize,
    rows: usize,
    panel: &'a [f32],
    /// Panel lines to ask the cache for meanwhile, one per line of `panel` read.
    ahead: &'a [f32],
    /// Add onto the tile (a later slice of the depth) instead of starting from zero.
    accumulate: bool,
}

/// The rows a layer's products will have, which decides its panels' shape.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Shape {
    Few,
    Many,
}

impl PackedLinear {
    /// `tile[i][c] (+)= sum_kk a[i][kk] * panel[kk][c]` for the call's rows (at most
    /// `self.rows`), the panel `self.width` wide.
    fn kernel(&self, call: &Call, tile: &mut [f32]) {
        let width = self.width;
        let lines = call.panel.len() / width;
        assert!(call.rows <= self.rows && tile.len() >= call.rows * width);
        assert!(call.rows == 0 || call.a.len() >= (call.rows - 1) * call.lda + lines);
        match (self.isa, width) {
            // SAFETY: `best` found AVX-512F on this CPU (a panel is only packed for the
            // kernel it chose); the slices' lengths are asserted above.
            #[cfg(target_arch = "x86_64")]
            (Isa::Avx512, WIDE) => unsafe { avx512::wide(call, tile) },
            // SAFETY: as above.
            #[cfg(target_arch = "x86_64")]
            (Isa::Avx512, _) => unsafe { avx512::kernel(call, tile) },
            // SAFETY: as above, AVX2 and FMA.
            #[cfg(target_arch = "x86_64")]
            (Isa::Avx2, _) => unsafe { avx2::kernel(call, tile) },
            _ => portable(call, tile, width),
        }
    }
}

/// The kernels: which one a CPU runs decides the panels' shape.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Isa {
    Avx512,
    Avx2,
    Portable,
}

impl Isa {
    /// The fastest this CPU has.
    fn best() -> Isa {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx512f") {
                return Isa::Avx512;
            }
            if std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma")
            {
                return Isa::Avx2;
            }
        }
        Isa::Portable
    }
}

fn portable(call: &Call, tile: &mut [f32], width: usize) {
    if !call.accumulate {
        tile.fill(0.0);
    }
    for i in 0..call.rows {
        let acc = &mut tile[i * width..(i + 1) * width];
        for (kk, line) in call.panel.chunks_exact(width).enumerate() {
            let a = call.a[i * call.lda + kk];
            acc.iter_mut().zip(line).for_each(|(c, b)| *c += a * b);
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod avx512 {
    use super::{Call, ROWS, WIDE, WIDTH as PANEL};
    use std::arch::x86_64::*;

    /// The caller checked the lengths (see `super::kernel`).
    #[target_feature(enable = "avx512f")]
    pub unsafe fn kernel(call: &Call, tile: &mut [f32]) {
        macro_rules! rows {
            ($($r:literal)*) => {
                match call.rows {
                    $($r => block::<$r>(call, tile),)*
                    _ => {}
                }
            };
        }
        rows!(1 2 3 4 5 6 7 8 9 10 11 12 13 14 15 16 17 18 19 20 21 22 23 24);
    }

    /// Up to 24 rows against a 16-column panel in one pass over it: each line of the
    /// panel (one register, one cache line) is loaded once for all of them.
    #[target_feature(enable = "avx512f")]
    #[inline]
    fn block<const R: usize>(call: &Call, tile: &mut [f32]) {
        let lines = call.panel.len() / PANEL;
        assert!(R <= ROWS && tile.len() >= R * PANEL);
        assert!(call.a.len() >= (R - 1) * call.lda + lines);
        let (a, b, t) = (call.a.as_ptr(), call.panel.as_ptr(), tile.as_mut_ptr());
        let mut acc = [_mm512_setzero_ps(); R];
        if call.accumulate {
            for (i, acc) in acc.iter_mut().enumerate() {
                // SAFETY: i < R: inside the tile (asserted above).
                *acc = unsafe { _mm512_loadu_ps(t.add(i * PANEL)) };
            }
        }
        let (ahead, asks) = (call.ahead.as_ptr(), call.ahead.len() / PANEL);
        for kk in 0..lines {
            if kk < asks {
                // SAFETY: kk < asks: inside `ahead`.
                let line = unsafe { ahead.add(kk * PANEL) } as *const i8;
                _mm_prefetch::<_MM_HINT_T0>(line);
            }
            // SAFETY: kk < lines, so the load stays inside the panel.
            let w = unsafe { _mm512_loadu_ps(b.add(kk * PANEL)) };
            for (i, acc) in acc.iter_mut().enumerate() {
                // SAFETY: i < R and kk < lines: inside `a` (asserted above).
                let x = _mm512_set1_ps(unsafe { *a.add(i * call.lda + kk) });
                *acc = _mm512_fmadd_ps(x, w, *acc);
            }
        }
        for (i, acc) in acc.iter().enumerate() {
            // SAFETY: i < R, so the store stays inside the tile.
            unsafe { _mm512_storeu_ps(t.add(i * PANEL), *acc) };
        }
    }

    /// Up to 6 rows against a 64-column panel (24 accumulators), for products of many rows.
    #[target_feature(enable = "avx512f")]
    pub unsafe fn wide(call: &Call, tile: &mut [f32]) {
        match call.rows {
            6 => wide_block::<6>(call, tile),
            5 => wide_block::<5>(call, tile),
            4 => wide_block::<4>(call, tile),
            3 => wide_block::<3>(call, tile),
            2 => wide_block::<2>(call, tile),
            1 => wide_block::<1>(call, tile),
            _ => {}
        }
    }

    #[target_feature(enable = "avx512f")]
    #[inline]
    fn wide_block<const R: usize>(call: &Call, tile: &mut [f32]) {
        let lines = call.panel.len() / WIDE;
        assert!(tile.len() >= R * WIDE);
        assert!(call.a.len() >= (R - 1) * call.lda + lines);
        let (a, b, t) = (call.a.as_ptr(), call.panel.as_ptr(), tile.as_mut_ptr());
        let mut acc = [[_mm512_setzero_ps(); 4]; R];
        if call.accumulate {
            for (i, acc) in acc.iter_mut().enumerate() {
                for (v, acc) in acc.iter_mut().enumerate() {
                    // SAFETY: i < R and v < 4: inside the tile (asserted above).
                    *acc = unsafe { _mm512_loadu_ps(t.add(i * WIDE + 16 * v)) };
                }
            }
        }
        let (ahead, asks) = (call.ahead.as_ptr(), call.ahead.len() / WIDE);
        for kk in 0..lines {
            if kk < asks {
                // A line of this panel is four cache lines.
                // SAFETY: kk < asks: inside `ahead`.
                let line = unsafe { ahead.add(kk * WIDE) } as *const i8;
                for c in 0..4 {
                    _mm_prefetch::<_MM_HINT_T0>(line.wrapping_add(64 * c));
                }
            }
            // SAFETY: kk < lines, so the loads stay inside the panel.
            let w: [__m512; 4] =
                std::array::from_fn(|v| unsafe { _mm512_loadu_ps(b.add(kk * WIDE + 16 * v)) });
            for (i, acc) in acc.iter_mut().enumerate() {
                // SAFETY: i < R and kk < lines: inside `a` (asserted above).
                let x = _mm512_set1_ps(unsafe { *a.add(i * call.lda + kk) });
                for v in 0..4 {
                    acc[v] = _mm512_fmadd_ps(x, w[v], acc[v]);
                }
            }
        }
        for (i, acc) in acc.iter().enumerate() {
            for (v, acc) in acc.iter().enumerate() {
                // SAFETY: i < R and v < 4, so the store stays inside the tile.
                unsafe { _mm512_storeu_ps(t.add(i * WIDE + 16 * v), *acc) };
            }
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use super::{Call, WIDTH as PANEL};
    use std::arch::x86_64::*;

    /// The caller checked the CPU and the lengths (see `super::Isa::kernel`).
    #[target_feature(enable = "avx2,fma")]
    pub unsafe fn kernel(call: &Call, tile: &mut [f32]) {
        match call.rows {
            6 => block::<6, 1>(call, tile),
            5 => block::<5, 1>(call, tile),
            4 => block::<4, 1>(call, tile),
            3 => block::<3, 1>(call, tile),
            // Few rows have few accumulators: a second set for the odd lines keeps 8
            // (4) chains of multiply-adds in flight.
            2 => block::<2, 2>(call, tile),
            1 => block::<1, 2>(call, tile),
            _ => {}
        }
    }

    /// `R` rows against the 16-column panel; `S` accumulator sets taking alternate lines.
    #[target_feature(enable = "avx2,fma")]
    #[inline]
    fn block<const R: usize, const S: usize>(call: &Call, tile: &mut [f32]) {
        let lines = call.panel.len() / PANEL;
        assert!(tile.len() >= R * PANEL);
        assert!(call.a.len() >= (R - 1) * call.lda + lines);
        let (a, b, t) = (call.a.as_ptr(), call.panel.as_ptr(), tile.as_mut_ptr());
        let mut acc = [[[_mm256_setzero_ps(); 2]; R]; S];
        if call.accumulate {
            for (i, acc) in acc[0].iter_mut().enumerate() {
                for (v, acc) in acc.iter_mut().enumerate() {
                    // SAFETY: i < R and v < 2: inside the tile (asserted above).
                    *acc = unsafe { _mm256_loadu_ps(t.add(i * PANEL + 8 * v)) };
                }
            }
        }
        let (ahead, asks) = (call.ahead.as_ptr(), call.ahead.len() / PANEL);
        for kk in 0..lines {
            if kk < asks {
                // SAFETY: kk < asks: inside `ahead`.
                _mm_prefetch::<_MM_HINT_T0>(unsafe { ahead.add(kk * PANEL) } as *const i8);
            }
            let set = &mut acc[kk % S];
            // SAFETY: kk < lines: inside the panel.
            let w: [__m256; 2] =
                std::array::from_fn(|v| unsafe { _mm256_loadu_ps(b.add(kk * PANEL + 8 * v)) });
            for (i, acc) in set.iter_mut().enumerate() {
                // SAFETY: i < R and kk < lines: inside `a` (asserted above).
                let x = _mm256_set1_ps(unsafe { *a.add(i * call.lda + kk) });
                acc[0] = _mm256_fmadd_ps(x, w[0], acc[0]);
                acc[1] = _mm256_fmadd_ps(x, w[1], acc[1]);
            }
        }
        let (first, rest) = acc.split_at(1);
        for (i, row) in first[0].iter().enumerate() {
            for (v, &sum) in row.iter().enumerate() {
                let sum = rest.iter().fold(sum, |s, set| _mm256_add_ps(s, set[i][v]));
                // SAFETY: i < R and v < 2, so the store stays inside the tile.
                unsafe { _mm256_storeu_ps(t.add(i * PANEL + 8 * v), sum) };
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

    /// Against the plain triple loop, in both panel shapes, over row counts that cover every
    /// kernel size, column counts that leave a partial panel, and a depth cut into slices.
    #[test]
    fn packed_product_is_the_plain_one() {
        let mut rng = SplitMix(9);
        for (m, k, n) in [
            (1, 7, 5),
            (10, 64, 96),
            (20, 128, 70),
            (17, 33, 200),
            (300, 96, 64),
            // Deeper than DEPTH: the depth in slices, each added onto the last.
            (13, 1700, 70),
        ] {
            let (x, w, b) = (
                random(m * k, &mut rng),
                random(k * n, &mut rng),
                random(n, &mut rng),
            );
            for make in [PackedLinear::new, PackedLinear::for_few_rows] {
                let y = make(&w, k, n, Some(&b)).forward(&x);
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
    }

    /// Every kernel this CPU can run, in each panel shape, gives the portable loop's tile,
    /// from zero and added onto a tile, with rows further apart than the panel is deep;
    /// and the whole product through each of them is the plain one.
    #[test]
    fn every_kernel_this_cpu_has_is_the_portable_one() {
        let best = Isa::best();
        let isas: Vec<Isa> = [Isa::Avx512, Isa::Avx2]
            .into_iter()
            .filter(|&isa| isa == best || (best == Isa::Avx512 && isa == Isa::Avx2))
            .collect();
        let mut rng = SplitMix(4);
        let (lines, lda) = (40, 57);
        for isa in isas {
            for shape in [Shape::Few, Shape::Many] {
                let layer = PackedLinear::for_isa(isa, shape, &[0.0; 4], 1, 4, None);
                let (width, most) = (layer.width, layer.rows);
                let (a, panel) = (
                    random(most * lda, &mut rng),
                    random(lines * width, &mut rng),
                );
                let start = random(TILE, &mut rng);
                for rows in 1..=most {
                    for accumulate in [false, true] {
                        let call = Call {
                            a: &a,
                            lda,
                            rows,
                            panel: &panel,
                            ahead: &[],
                            accumulate,
                        };
                        let (mut fast, mut plain) = (start.clone(), start.clone());
                        layer.kernel(&call, &mut fast);
                        portable(&call, &mut plain, width);
                        for (x, y) in fast[..rows * width].iter().zip(&plain[..rows * width]) {
                            assert!(
                                (x - y).abs() < 1e-4,
                                "{isa:?} {shape:?}, {rows} rows: {x} vs {y}"
                            );
                        }
                    }
                }
                let (m, k, n) = (29, 900, 40);
                let (x, w) = (random(m * k, &mut rng), random(k * n, &mut rng));
                let y = PackedLinear::for_isa(isa, shape, &w, k, n, None).forward(&x);
                let plain = PackedLinear::for_isa(Isa::Portable, shape, &w, k, n, None).forward(&x);
                for (p, q) in y.iter().zip(&plain) {
                    assert!((p - q).abs() < 1e-3, "{isa:?} {shape:?}: {p} vs {q}");
                }
            }
        }
    }
}
