//! A trained policy: stored and loaded, sampled (DDIM, one step), scored against the
//! hold. It may use the rooms below it: `kernels`, `diffusion`, `network`, `inference`.

pub(super) mod checkpoint;
pub(super) mod modes;
pub(super) mod sample;
