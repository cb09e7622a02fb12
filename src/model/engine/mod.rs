//! The policy run live: the real-time engine, the delay-compensating player, replays and
//! their timing. It may use `policy` and every room below it, never `training`.

pub(super) mod execution;
pub(super) mod frame_stage;
pub(super) mod infer;
pub(super) mod player;
pub(super) mod replay;
pub(super) mod timing;
