//! The backend's kernels: burn operations with backward passes of their own (convolution,
//! batch and layer norm, softmax) and the packed CPU GEMMs. They use nothing else of `model`.

pub(super) mod batch_norm;
pub(super) mod conv;
pub(super) mod flex_host;
pub(super) mod host;
pub(super) mod layer_norm;
pub(super) mod packed;
pub(super) mod softmax;
pub(super) mod team;
pub(super) mod winograd;
