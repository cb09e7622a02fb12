//! One matrix product, every operand given by its strides: the kernels' multiplies
//! (convolution, attention heads, linear layers) read and write their operands in place,
//! without copying a transposed or interleaved block out first.

/// Products of at least this many multiply-adds are split over rayon's threads (burn-flex's
/// own threshold): below it the split costs more than it saves.
const PARALLEL_FROM: usize = 192 * 192 * 192;

/// `dst [m, n] (+)= lhs [m, k] rhs [k, n]` on the calling thread. `dst`'s rows are
/// `dst_rs` apart (its columns adjacent); `lhs` and `rhs` are given by their row and
/// column strides. Only `dst`'s `m x n` block is written.
#[allow(clippy::too_many_arguments)]
pub(crate) fn product(
    sizes: (usize, usize, usize),
    dst: (&mut [f32], usize),
    accumulate: bool,
    lhs: &[f32],
    lhs_strides: (usize, usize),
    rhs: &[f32],
    rhs_strides: (usize, usize),
) {
    let operands = (lhs, lhs_strides, rhs, rhs_strides);
    product_on(gemm::Parallelism::None, sizes, dst, accumulate, operands);
}

/// [`product`] over rayon's threads where it is large enough to gain from them, its
/// operands as [`Operands`].
pub(crate) fn threaded_product(
    sizes: (usize, usize, usize),
    dst: (&mut [f32], usize),
    accumulate: bool,
    operands: Operands,
) {
    let (m, n, k) = sizes;
    let threads = match m.saturating_mul(n).saturating_mul(k) >= PARALLEL_FROM {
        true => gemm::Parallelism::Rayon(0),
        false => gemm::Parallelism::None,
    };
    product_on(threads, sizes, dst, accumulate, operands);
}

/// The sum of what `f(run, sum)` adds into `sum` (`size` zeros to begin with) for each
/// thread's contiguous run of `items` (a batch's frames), the threads' sums added at the
/// end: a weights' gradient summed over frames. rayon's own splitting of a fold would make
/// a sum per piece, each as large as the result.
pub(crate) fn summed_over_threads<F>(items: usize, size: usize, f: F) -> Vec<f32>
where
    F: Fn(std::ops::Range<usize>, &mut [f32]) + Sync,
{
    use rayon::prelude::*;
    let parts = rayon::current_num_threads().clamp(1, items.max(1));
    let per_part = items.div_ceil(parts);
    let sums: Vec<Vec<f32>> = (0..parts)
        .into_par_iter()
        .map(|part| {
            let mut sum = vec![0f32; size];
            f(
                part * per_part..((part + 1) * per_part).min(items),
                &mut sum,
            );
            sum
        })
        .collect();
    let mut sums = sums.into_iter();
    let mut total = sums.next().unwrap_or_else(|| vec![0f32; size]);
    for part in sums {
        total.iter_mut().zip(&part).for_each(|(a, b)| *a += b);
    }
    total
}

/// The operands of a product: `lhs` and its row and column strides, `rhs` and its.
pub(crate) type Operands<'a> = (&'a [f32], (usize, usize), &'a [f32], (usize, usize));

/// [`product`] on `parallelism`'s threads.
fn product_on(
    parallelism: gemm::Parallelism,
    (m, n, k): (usize, usize, usize),
    (dst, dst_rs): (&mut [f32], usize),
    accumulate: bool,
    (lhs, (lhs_rs, lhs_cs), rhs, (rhs_rs, rhs_cs)): Operands,
) {
    let last = |rs: usize, cs: usize, rows: usize, cols: usize| (rows - 1) * rs + (cols - 1) * cs;
    if m == 0 || n == 0 {
        return;
    }
    assert!(dst.len() > last(dst_rs, 1, m, n));
    if k == 0 {
        if !accumulate {
            dst.chunks_mut(dst_rs.max(1))
                .take(m)
                .for_each(|row| row[..n].fill(0.0));
        }
        return;
    }
    assert!(lhs.len() > last(lhs_rs, lhs_cs, m, k));
    assert!(rhs.len() > last(rhs_rs, rhs_cs, k, n));
    // SAFETY: the asserts above keep every index the product reads or writes inside the
    // slices; `dst` is borrowed mutably and does not alias the operands.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            dst_rs as isize,
            accumulate,
            lhs.as_ptr(),
            lhs_cs as isize,
            lhs_rs as isize,
            rhs.as_ptr(),
            rhs_cs as isize,
            rhs_rs as isize,
            1.0,
            1.0,
            false,
            false,
            false,
            parallelism,
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A product into every other column of a wider buffer, from a transposed operand,
    /// against the sum written out; the columns between are left alone.
    #[test]
    fn strided_product_is_the_sum() {
        let (m, n, k) = (3, 2, 4);
        let lhs: Vec<f32> = (0..m * k).map(|i| i as f32 * 0.5 - 2.0).collect();
        // rhs stored transposed: element (c, j) at j * k + c.
        let rhs_t: Vec<f32> = (0..k * n).map(|i| (i as f32).sin()).collect();
        let dst_rs = 5;
        let mut dst = vec![7.0f32; m * dst_rs];
        product(
            (m, n, k),
            (&mut dst[1..], dst_rs),
            false,
            &lhs,
            (k, 1),
            &rhs_t,
            (1, k),
        );
        for i in 0..m {
            for j in 0..n {
                let want: f32 = (0..k).map(|c| lhs[i * k + c] * rhs_t[j * k + c]).sum();
                assert!((dst[1 + i * dst_rs + j] - want).abs() < 1e-5);
            }
            assert_eq!(dst[i * dst_rs], 7.0);
            assert!(dst[i * dst_rs + 3..(i + 1) * dst_rs]
                .iter()
                .all(|&v| v == 7.0));
        }
    }
}
