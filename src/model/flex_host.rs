//! Flex tensors as slices on the host, for the kernels of our backend extensions
//! (`batch_norm`, `conv`): float tensors in, contiguous `f32` out and back.

use burn::backend::flex::{FlexTensor, Layout};
use burn::tensor::{Bytes, DType, Shape};

/// `x` with its elements contiguous from the start of its storage (a copy only where
/// they are not).
pub(super) fn contiguous(x: FlexTensor) -> FlexTensor {
    match x.as_slice::<f32>().is_some() {
        true => x,
        false => x.to_contiguous(),
    }
}

/// The elements of a contiguous `f32` tensor (empty for any other).
pub(super) fn f32s(x: &FlexTensor) -> &[f32] {
    x.as_slice::<f32>().unwrap_or_default()
}

/// A contiguous `f32` tensor of `shape` holding `values`.
pub(super) fn tensor(values: Vec<f32>, shape: Shape) -> FlexTensor {
    FlexTensor::new(
        Bytes::from_elems(values),
        Layout::contiguous(shape),
        DType::F32,
    )
}
