//! Tensors to and from host vectors: what the kernels, the packed inference path and the
//! tests read a tensor's values with.

use burn::tensor::{Device, Tensor, TensorData};

/// A `[b, f, d]` tensor holding `v`.
pub fn tensor3(v: Vec<f32>, shape: [usize; 3], device: &Device) -> Tensor<3> {
    Tensor::from_data(TensorData::new(v, shape), device)
}

/// A tensor's values, on the host.
pub fn host<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().unwrap_or_default()
}
