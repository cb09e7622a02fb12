//! The network re-laid for fast CPU inference: packed weights, Winograd convolutions, the
//! frozen backbones. It may use `kernels`, `diffusion` and `network`.

pub(super) mod frame_encoder;
pub(super) mod frozen;
pub(super) mod packed_net;
