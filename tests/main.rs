//! The integration tests, a module per file, in one binary (`autotests = false` in
//! Cargo.toml): `cargo test --test integration model::` runs one file's tests. Three files
//! are binaries of their own: `fuzz_regressions.rs` (it caps its process's address space),
//! `ros2.rs` and `sim.rs` (live over DDS in real time, so they run alone, as a robot would).

mod common;

mod architecture;
mod cli;
mod diffusers;
mod hostile;
mod import;
mod inference;
mod lerobot;
mod mcap_conformance;
mod model;
mod modes;
mod python_package;
mod robot_fixtures;
mod rosbag2_fixtures;
mod stats_filter;
mod stores;
mod synth_bags;
mod torch_reference;
mod windows;
