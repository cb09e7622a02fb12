//! Diffusion as arithmetic: the noise schedule, the objective's names and weights, the
//! noise. It knows no network; it may use `kernels`.

pub(super) mod noise;
pub(super) mod schedule;
