//! Flex tensors as slices on the host, for the kernels of our backend extensions
//! (`batch_norm`, `conv`): float tensors in, contiguous `f32` out and back.

use burn::backend::flex::{FlexTensor, Layout};
use burn::tensor::{Bytes, DType, Shape};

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

/// A buffer of `len` floats for an output its kernel writes whole, not cleared first as
/// `vec![0.0; len]` clears it: in training the outputs come from reused blocks of glibc's
/// heap, which `calloc` clears with a `memset` (4.5% of a training step's samples without
/// images, 3.5% with them).
///
/// # Safety
/// The caller writes every element before anything reads one (a product that overwrites
/// its output, a map over every chunk), and lets no element be read before that.
pub(crate) unsafe fn unwritten(len: usize) -> Vec<f32> {
    let mut v = Vec::with_capacity(len);
    // SAFETY: the capacity is `len`; an `f32` has no invalid bit patterns, and the caller
    // writes every element before any is read.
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
