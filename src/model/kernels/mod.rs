//! The backend's kernels: burn operations with backward passes of their own (convolution,
//! attention, batch and layer norm, linear layers, max pooling, dropout, GELU), AdamW's update in one pass, and the packed CPU GEMMs. They use nothing else of `model`.

pub(super) mod adamw;
pub(super) mod attention;
pub(super) mod batch_norm;
pub(super) mod conv;
pub(super) mod dropout;
pub(super) mod flex_host;
pub(super) mod gelu;
pub(super) mod host;
pub(super) mod layer_norm;
pub(super) mod linear;
pub(super) mod max_pool;
pub(super) mod packed;
pub(super) mod product;
pub(super) mod team;
pub(super) mod transpose;
pub(super) mod vector_math;
pub(super) mod winograd;
