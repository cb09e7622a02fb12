//! Training and distillation: the split, the loss and its gradients, the run with its
//! checkpoints and curve. It may use `policy` and every room below it.

pub(super) mod adamw;
pub(super) mod curve;
pub(super) mod distill;
pub(super) mod gradients;
pub(super) mod split;
pub(super) mod train;
