//! `exp` and `erf` without branches, so that a loop over a slice compiles to vector code:
//! the softmax of the attention and GELU, forward and backward; and sums in lanes. glibc's `expf` and libm's
//! `erff` are called once an element; these run eight elements an instruction on AVX2.
//!
//! `exp` is Cephes' `expf` (range reduction by `ln 2` in two parts, a degree-5 polynomial,
//! the exponent put in by its bits): within 2 ulp. `erf` is Abramowitz and Stegun 7.1.26
//! with that `exp`, PyTorch's vectorised `erf`: within 1.5e-7 absolutely in exact arithmetic, 6e-7 in `f32`.

/// `e^x`, held at `e^-87.3` (near the smallest normal `f32`) below -87.3 and at `e^88.376` (near
/// the largest) above 88.7.
#[inline(always)]
pub fn exp(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    const LN2_HI: f32 = 0.693_359_4;
    const LN2_LO: f32 = -2.121_944_4e-4;
    let x = x.clamp(-87.3, 88.376);
    let n = (x * LOG2E + 0.5).floor();
    let r = x - n * LN2_HI - n * LN2_LO;
    let p = 1.987_569_1e-4_f32;
    let p = p.mul_add(r, 1.398_199_9e-3);
    let p = p.mul_add(r, 8.333_452e-3);
    let p = p.mul_add(r, 4.166_579_6e-2);
    let p = p.mul_add(r, 1.666_666_5e-1);
    let p = p.mul_add(r, 0.5);
    let e = p.mul_add(r * r, r) + 1.0;
    e * f32::from_bits(((n as i32 + 127) as u32) << 23)
}

/// The error function.
#[inline(always)]
pub fn erf(x: f32) -> f32 {
    const P: f32 = 0.327_591_1;
    const A: [f32; 5] = [
        0.254_829_6,
        -0.284_496_74,
        1.421_413_7,
        -1.453_152_1,
        1.061_405_4,
    ];
    let a = x.abs();
    let t = 1.0 / P.mul_add(a, 1.0);
    let poly = A[4]
        .mul_add(t, A[3])
        .mul_add(t, A[2])
        .mul_add(t, A[1])
        .mul_add(t, A[0])
        * t;
    let y = 1.0 - poly * exp(-a * a);
    y.copysign(x)
}

/// `out[i] = f(x[i], y[i])` over the slices (the shorter's length), in vector code where
/// the CPU has AVX2 and FMA.
pub fn zip_map(x: &[f32], y: &[f32], out: &mut [f32], f: impl Fn(f32, f32) -> f32 + Copy) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
        // SAFETY: the CPU has the features the function is compiled for.
        return unsafe { zip_map_avx2(x, y, out, f) };
    }
    zip_map_portable(x, y, out, f)
}

/// `v[i] = f(v[i])` in place, in vector code where the CPU has AVX2 and FMA.
pub fn map_in_place(v: &mut [f32], f: impl Fn(f32) -> f32 + Copy) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
        // SAFETY: the CPU has the features the function is compiled for.
        return unsafe { map_in_place_avx2(v, f) };
    }
    v.iter_mut().for_each(|v| *v = f(*v));
}

/// `out[i] = f(i, x[i])` over the slices (the shorter's length), in vector code where the
/// CPU has AVX2 and FMA.
pub fn map_indexed(x: &[f32], out: &mut [f32], f: impl Fn(usize, f32) -> f32 + Copy) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
        // SAFETY: the CPU has the features the function is compiled for.
        return unsafe { map_indexed_avx2(x, out, f) };
    }
    map_indexed_portable(x, out, f)
}

/// `Σ x[i]`, in sums side by side ([`sum_zip`]): a sum in order, one element after
/// another, compiles to scalar code.
#[inline(always)]
pub fn sum(x: &[f32]) -> f32 {
    sum_zip(x, x, |x, _| x)
}

/// `Σ x[i] y[i]` (the shorter's length), in sums side by side ([`sum_zip`]).
#[inline(always)]
pub fn dot(x: &[f32], y: &[f32]) -> f32 {
    sum_zip(x, y, |x, y| x * y)
}

/// The largest element (`-inf` for none), eight lanes side by side.
pub fn max(x: &[f32]) -> f32 {
    let mut lanes = [f32::NEG_INFINITY; 8];
    let chunks = x.chunks_exact(8);
    let tail = chunks.remainder();
    for c in chunks {
        for (l, &v) in lanes.iter_mut().zip(c) {
            *l = if v > *l { v } else { *l };
        }
    }
    let m = tail.iter().fold(f32::NEG_INFINITY, |m, &v| m.max(v));
    lanes.iter().fold(m, |m, &v| m.max(v))
}

/// `Σ f(x[i], y[i])` (the shorter's length), in 16 sums side by side: a sum in one would be
/// a long dependency chain, which the compiler may not reorder.
#[inline(always)]
pub fn sum_zip(x: &[f32], y: &[f32], f: impl Fn(f32, f32) -> f32) -> f32 {
    let n = x.len().min(y.len());
    let (x, y) = (&x[..n], &y[..n]);
    let mut lanes = [0f32; 16];
    let (xc, yc) = (x.chunks_exact(16), y.chunks_exact(16));
    let tail: f32 = xc
        .remainder()
        .iter()
        .zip(yc.remainder())
        .map(|(&x, &y)| f(x, y))
        .sum();
    for (xc, yc) in xc.zip(yc) {
        for ((l, &x), &y) in lanes.iter_mut().zip(xc).zip(yc) {
            *l += f(x, y);
        }
    }
    // Halves added pairwise (a few vector adds), not the 16 lanes one after another: a
    // chain of 15 dependent adds cost more than the products (the inference attention's
    // scores are 64-long dots).
    let mut width = 16;
    while width > 1 {
        width /= 2;
        for l in 0..width {
            lanes[l] += lanes[l + width];
        }
    }
    lanes[0] + tail
}

#[inline(always)]
fn map_indexed_portable(x: &[f32], out: &mut [f32], f: impl Fn(usize, f32) -> f32) {
    for (i, (o, &x)) in out.iter_mut().zip(x).enumerate() {
        *o = f(i, x);
    }
}

#[inline(always)]
fn zip_map_portable(x: &[f32], y: &[f32], out: &mut [f32], f: impl Fn(f32, f32) -> f32) {
    for (o, (&x, &y)) in out.iter_mut().zip(x.iter().zip(y)) {
        *o = f(x, y);
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn zip_map_avx2(x: &[f32], y: &[f32], out: &mut [f32], f: impl Fn(f32, f32) -> f32) {
    zip_map_portable(x, y, out, f)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn map_indexed_avx2(x: &[f32], out: &mut [f32], f: impl Fn(usize, f32) -> f32) {
    map_indexed_portable(x, out, f)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn map_in_place_avx2(v: &mut [f32], f: impl Fn(f32) -> f32) {
    v.iter_mut().for_each(|v| *v = f(*v));
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Against the standard library's (f64) over the range the kernels meet.
    #[test]
    fn exp_and_erf_are_within_their_bounds() {
        let (mut worst_exp, mut worst_erf) = (0f64, 0f64);
        for i in 0..=200_000 {
            let x = -30.0 + 60.0 * i as f32 / 200_000.0;
            let e = (x as f64).exp();
            worst_exp = worst_exp.max((exp(x) as f64 - e).abs() / e);
            let want = libm::erf(x as f64);
            worst_erf = worst_erf.max((erf(x) as f64 - want).abs());
        }
        assert!(worst_exp < 3e-7, "exp: {worst_exp} relative");
        assert!(worst_erf < 1e-6, "erf: {worst_erf}");
        assert!(exp(-200.0) <= 1.3e-38);
        assert!(exp(100.0).is_finite());
        assert!(erf(0.0).abs() < 1e-6 && erf(-1e-3) < 0.0);
    }

    /// The sums in lanes are the sums in order (to rounding), over lengths with and without
    /// a tail; the largest element is found wherever it is.
    #[test]
    fn reductions_in_lanes() {
        for n in [0usize, 5, 8, 37, 1000] {
            let x: Vec<f32> = (0..n)
                .map(|i| ((i * 7919) % 113) as f32 * 0.01 - 0.5)
                .collect();
            let y: Vec<f32> = (0..n).map(|i| (i as f32 * 0.37).sin()).collect();
            let want_sum: f64 = x.iter().map(|&v| v as f64).sum();
            let want_dot: f64 = x.iter().zip(&y).map(|(&a, &b)| a as f64 * b as f64).sum();
            assert!((sum(&x) as f64 - want_sum).abs() < 1e-4, "sum of {n}");
            assert!((dot(&x, &y) as f64 - want_dot).abs() < 1e-4, "dot of {n}");
            for at in [0, n / 2, n.saturating_sub(1)]
                .into_iter()
                .filter(|_| n > 0)
            {
                let mut z = x.clone();
                z[at] = 9.0;
                assert_eq!(max(&z), 9.0, "max at {at} of {n}");
            }
        }
        assert_eq!(max(&[]), f32::NEG_INFINITY);
    }

    /// The vector and portable loops agree.
    #[test]
    fn the_loops_apply_the_function() {
        let x: Vec<f32> = (0..37).map(|i| i as f32 * 0.3 - 5.0).collect();
        let y: Vec<f32> = (0..37).map(|i| i as f32 * -0.1).collect();
        let mut out = vec![0f32; 37];
        zip_map(&x, &y, &mut out, |x, y| erf(x) * y);
        let mut v = x.clone();
        map_in_place(&mut v, exp);
        let mut indexed = vec![0f32; 37];
        map_indexed(&x, &mut indexed, |i, x| x * i as f32);
        for i in 0..37 {
            assert_eq!(out[i], erf(x[i]) * y[i]);
            assert_eq!(v[i], exp(x[i]));
            assert_eq!(indexed[i], x[i] * i as f32);
        }
    }
}
