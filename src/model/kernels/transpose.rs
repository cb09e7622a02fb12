//! A matrix transposed into another buffer, eight by eight in AVX2 registers: the
//! channels-last copies that training's Winograd convolutions make of every frame and of
//! their outputs (`conv.rs`). Element by element that copy was 6.4% of an image training
//! step; it is a permutation, so both paths give the same bits.

/// `dst [cols, rows]` = `src [rows, cols]`ᵀ.
///
/// # Panics
/// If `rows` does not divide `src`'s length or `dst` is shorter than `src`.
pub fn transpose(src: &[f32], rows: usize, dst: &mut [f32]) {
    let cols = src.len().checked_div(rows).unwrap_or(0);
    assert_eq!(
        rows * cols,
        src.len(),
        "{rows} rows do not divide {}",
        src.len()
    );
    assert!(
        dst.len() >= src.len(),
        "a destination of {} < {}",
        dst.len(),
        src.len()
    );
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: AVX2 is present, and the shapes were checked above.
        unsafe { avx2::transpose(src, (rows, cols), dst) };
        return;
    }
    portable(src, (rows, cols), dst);
}

/// Element by element, in blocks of 32 that stay in the cache.
fn portable(src: &[f32], (rows, cols): (usize, usize), dst: &mut [f32]) {
    const BLOCK: usize = 32;
    for r0 in (0..rows).step_by(BLOCK) {
        for c0 in (0..cols).step_by(BLOCK) {
            for r in r0..(r0 + BLOCK).min(rows) {
                for c in c0..(c0 + BLOCK).min(cols) {
                    dst[c * rows + r] = src[r * cols + c];
                }
            }
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use std::arch::x86_64::*;

    /// Rows and columns in blocks of 8 (the last rows and columns of a shape not a multiple
    /// of 8 by the portable loop), 64 by 64 at a time so both sides stay in the L1 cache.
    ///
    /// # Safety
    /// AVX2 must be present; `rows * cols == src.len() <= dst.len()`.
    #[target_feature(enable = "avx2")]
    pub unsafe fn transpose(src: &[f32], (rows, cols): (usize, usize), dst: &mut [f32]) {
        const BLOCK: usize = 64;
        let (full_rows, full_cols) = (rows / 8 * 8, cols / 8 * 8);
        for r0 in (0..full_rows).step_by(BLOCK) {
            for c0 in (0..full_cols).step_by(BLOCK) {
                for r in (r0..(r0 + BLOCK).min(full_rows)).step_by(8) {
                    for c in (c0..(c0 + BLOCK).min(full_cols)).step_by(8) {
                        // SAFETY: rows r..r+8 and columns c..c+8 lie inside both matrices.
                        unsafe {
                            eight(
                                src.as_ptr().add(r * cols + c),
                                cols,
                                dst.as_mut_ptr().add(c * rows + r),
                                rows,
                            )
                        };
                    }
                }
            }
        }
        // The edges: every column past the last block of 8, and every row past it.
        for r in 0..rows {
            let from = if r < full_rows { full_cols } else { 0 };
            for c in from..cols {
                dst[c * rows + r] = src[r * cols + c];
            }
        }
    }

    /// An 8x8 block from `src` (rows `stride` apart) to `dst` (rows `out_stride` apart),
    /// transposed: pairs interleaved, then quads, then the 128-bit halves swapped.
    ///
    /// # Safety
    /// Eight rows of eight at `src` and at `dst` must be in bounds.
    #[target_feature(enable = "avx2")]
    unsafe fn eight(src: *const f32, stride: usize, dst: *mut f32, out_stride: usize) {
        // SAFETY: the caller's bounds.
        unsafe {
            let r = |i: usize| _mm256_loadu_ps(src.add(i * stride));
            let (r0, r1, r2, r3) = (r(0), r(1), r(2), r(3));
            let (r4, r5, r6, r7) = (r(4), r(5), r(6), r(7));
            let (t0, t1) = (_mm256_unpacklo_ps(r0, r1), _mm256_unpackhi_ps(r0, r1));
            let (t2, t3) = (_mm256_unpacklo_ps(r2, r3), _mm256_unpackhi_ps(r2, r3));
            let (t4, t5) = (_mm256_unpacklo_ps(r4, r5), _mm256_unpackhi_ps(r4, r5));
            let (t6, t7) = (_mm256_unpacklo_ps(r6, r7), _mm256_unpackhi_ps(r6, r7));
            let u0 = _mm256_shuffle_ps::<0x44>(t0, t2);
            let u1 = _mm256_shuffle_ps::<0xEE>(t0, t2);
            let u2 = _mm256_shuffle_ps::<0x44>(t1, t3);
            let u3 = _mm256_shuffle_ps::<0xEE>(t1, t3);
            let u4 = _mm256_shuffle_ps::<0x44>(t4, t6);
            let u5 = _mm256_shuffle_ps::<0xEE>(t4, t6);
            let u6 = _mm256_shuffle_ps::<0x44>(t5, t7);
            let u7 = _mm256_shuffle_ps::<0xEE>(t5, t7);
            let w = |i: usize, v: __m256| _mm256_storeu_ps(dst.add(i * out_stride), v);
            w(0, _mm256_permute2f128_ps::<0x20>(u0, u4));
            w(1, _mm256_permute2f128_ps::<0x20>(u1, u5));
            w(2, _mm256_permute2f128_ps::<0x20>(u2, u6));
            w(3, _mm256_permute2f128_ps::<0x20>(u3, u7));
            w(4, _mm256_permute2f128_ps::<0x31>(u0, u4));
            w(5, _mm256_permute2f128_ps::<0x31>(u1, u5));
            w(6, _mm256_permute2f128_ps::<0x31>(u2, u6));
            w(7, _mm256_permute2f128_ps::<0x31>(u3, u7));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every element lands at its transposed place, on shapes with and without edges past
    /// the blocks of 8 and of 64, by both paths.
    #[test]
    fn transposes_every_shape() {
        for (rows, cols) in [
            (1, 1),
            (3, 5),
            (8, 8),
            (9, 17),
            (64, 3136),
            (130, 71),
            (7, 200),
        ] {
            let src: Vec<f32> = (0..rows * cols).map(|i| i as f32).collect();
            let mut fast = vec![-1f32; rows * cols];
            transpose(&src, rows, &mut fast);
            let mut plain = vec![-1f32; rows * cols];
            portable(&src, (rows, cols), &mut plain);
            for r in 0..rows {
                for c in 0..cols {
                    assert_eq!(
                        fast[c * rows + r],
                        src[r * cols + c],
                        "{rows}x{cols} at {r},{c}"
                    );
                }
            }
            assert_eq!(fast, plain, "{rows}x{cols}");
        }
    }
}
