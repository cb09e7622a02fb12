//! Flex tensors as slices on the host, for the kernels of our backend extensions
//! (`batch_norm`, `conv`): float tensors in, contiguous `f32` out and back.

use burn::backend::flex::{FlexTensor, Layout};
use burn::tensor::{Bytes, DType, Shape};
use rayon::prelude::*;
use std::mem::MaybeUninit;

/// `x` with its elements contiguous from the start of its storage (a copy only where
/// they are not).
pub(crate) fn contiguous(x: FlexTensor) -> FlexTensor {
    match x.as_slice::<f32>().is_some() {
        true => x,
        false => x.to_contiguous(),
    }
}

/// The elements of a contiguous `f32` tensor (empty for any other).
pub(crate) fn f32s(x: &FlexTensor) -> &[f32] {
    x.as_slice::<f32>().unwrap_or_default()
}

/// `len` floats written plane by plane, `write(p, plane)` writing plane `p` (of `plane`
/// floats; at least `min_planes` to a task) on rayon's threads, without clearing them
/// first as `vec![0.0; len]` does: in training the outputs come from reused blocks of
/// glibc's heap, which `calloc` clears with a `memset` (batch norm's two outputs: 1.5% of
/// an image training step's samples).
///
/// # Safety
/// `write` must write every element of each plane it is given.
pub(crate) unsafe fn written_by_planes<F>(
    len: usize,
    plane: usize,
    min_planes: usize,
    write: F,
) -> Vec<f32>
where
    F: Fn(usize, &mut [MaybeUninit<f32>]) + Sync,
{
    let mut v = Vec::with_capacity(len);
    v.spare_capacity_mut()[..len]
        .par_chunks_mut(plane.max(1))
        .enumerate()
        .with_min_len(min_planes.max(1))
        .for_each(|(p, out)| write(p, out));
    // SAFETY: the first `len` elements are written (the caller's contract on `write`).
    unsafe { v.set_len(len) };
    v
}

/// A contiguous `f32` tensor of `shape` holding `values`.
pub(crate) fn tensor(values: Vec<f32>, shape: Shape) -> FlexTensor {
    FlexTensor::new(
        Bytes::from_elems(values),
        Layout::contiguous(shape),
        DType::F32,
    )
}

/// The elements of a tensor, for tests.
#[cfg(test)]
pub(crate) fn values(t: FlexTensor) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().unwrap_or_default()
}

/// A tensor of `dims` drawn uniformly from `lo..hi`, for tests.
#[cfg(test)]
pub(crate) fn uniform(
    rng: &mut crate::rng::SplitMix,
    dims: &[usize],
    lo: f64,
    hi: f64,
) -> FlexTensor {
    let n = dims.iter().product();
    let v: Vec<f32> = (0..n).map(|_| rng.uniform(lo, hi) as f32).collect();
    tensor(v, Shape::from(dims.to_vec()))
}

/// The largest difference between two tensors' elements, against the first one's scale,
/// for tests.
#[cfg(test)]
pub(crate) fn gap(a: FlexTensor, b: FlexTensor) -> f32 {
    let (a, b) = (values(a), values(b));
    assert_eq!(a.len(), b.len(), "the tensors' sizes");
    let scale = a.iter().fold(1e-3f32, |m, v| m.max(v.abs()));
    let worst = a
        .iter()
        .zip(&b)
        .fold(0f32, |m, (a, b)| m.max((a - b).abs()));
    worst / scale
}
