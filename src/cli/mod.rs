//! The `soccerdata` command line: one module per command, each an `Args` struct and a
//! `run(args) -> Result<ExitCode>`; parsing and output only, the work is in the library.

mod bench;
mod cat;
mod config;
mod convert;
mod distill;
mod drive;
mod embed;
mod export;
mod filter;
mod fixture;
mod import;
mod info;
mod merge;
mod play;
mod policy;
mod record;
mod replay;
mod sample;
mod stats;
mod train;
mod window;

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use soccerdata::bag::{Bag, OpenOptions};
use soccerdata::store::Dataset;

#[derive(Parser)]
#[command(
    name = "soccerdata",
    version,
    about = "ROS 2 robot-soccer recordings: read, import, train"
)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Topics, types, counts, rates, time range and compression of a bag.
    Info(info::Args),
    /// Every message decoded, one line each, in file order.
    Cat(cat::Args),
    /// Imports bags into a dataset: causally resampled, Parquet shards or SQLite.
    Import(import::Args),
    /// One training window (and optionally a picture of it).
    Window(window::Args),
    /// The paper's Table 1 for a dataset, per team and event, per recording; an HTML report.
    Stats(stats::Args),
    /// Finds standing-still windows, reports them and stores the mask in the dataset.
    Filter(filter::Args),
    /// Copies a dataset into the other backend, or exports it as a LeRobot v3 dataset.
    Convert(convert::Args),
    /// Merges datasets (e.g. the shards of `import --shard`) into one.
    Merge(merge::Args),
    /// Writes one recording back to a ROS 2 MCAP.
    Export(export::Args),
    /// Writes a deterministic Bit-Bots-shaped bag (for tests, benchmarks and the sample).
    Fixture(fixture::Args),
    /// A model preset or config file, resolved: the network it builds, or `--json` the file.
    Config(config::Args),
    /// Runs a frozen backbone once over every stored frame and stores its features.
    Embed(embed::Args),
    /// Trains the diffusion policy on a dataset (DDPM, AdamW, checkpoints in MODEL_DIR).
    Train(train::Args),
    /// A sampled trajectory for one window, next to the recorded target.
    Sample(sample::Args),
    /// Distills a trained model into a one-step student (encoders frozen, decoder trained
    /// to reproduce the teacher's deterministic DDIM from the same noise).
    Distill(distill::Args),
    /// Runs a model over a recorded bag as if live: latency per step and the error of the
    /// executed (delay-compensated) commands against the recorded ones.
    Replay(replay::Args),
    /// Publishes a recorded bag over ROS 2 (DDS) in real time, for `drive` or any ROS 2 tool.
    Play(play::Args),
    /// Records a ROS 2 domain's topics to an MCAP bag (as `ros2 bag record`), until Ctrl-C.
    Record(record::Args),
    /// Runs the policy as a live ROS 2 node: the robot's sensors in, its joint commands out.
    Drive(drive::Args),
    /// Benchmarks (figures on stdout, never asserted).
    Bench(bench::Args),
}

/// Runs the parsed command.
pub fn run(cli: Cli) -> Result<ExitCode> {
    match cli.command {
        Command::Info(a) => info::run(a),
        Command::Cat(a) => cat::run(a),
        Command::Import(a) => import::run(a),
        Command::Window(a) => window::run(a),
        Command::Stats(a) => stats::run(a),
        Command::Filter(a) => filter::run(a),
        Command::Convert(a) => convert::run(a),
        Command::Merge(a) => merge::run(a),
        Command::Export(a) => export::run(a),
        Command::Fixture(a) => fixture::run(a),
        Command::Config(a) => config::run(a),
        Command::Embed(a) => embed::run(a),
        Command::Train(a) => train::run(a),
        Command::Sample(a) => sample::run(a),
        Command::Distill(a) => distill::run(a),
        Command::Replay(a) => replay::run(a),
        Command::Play(a) => play::run(a),
        Command::Record(a) => record::run(a),
        Command::Drive(a) => drive::run(a),
        Command::Bench(a) => bench::run(a),
    }
}

/// Set by Ctrl-C (SIGINT) or SIGTERM once this is called: long-running commands watch it
/// and stop cleanly, reporting what they did.
fn stop_on_ctrl_c() -> &'static std::sync::atomic::AtomicBool {
    static STOP: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);
    extern "C" fn on_signal(_: libc::c_int) {
        STOP.store(true, std::sync::atomic::Ordering::Relaxed);
    }
    let handler = on_signal as extern "C" fn(libc::c_int) as libc::sighandler_t;
    // SAFETY: the handler only stores to an atomic, which is async-signal-safe.
    unsafe {
        libc::signal(libc::SIGINT, handler);
        libc::signal(libc::SIGTERM, handler);
    }
    &STOP
}

/// A result on stdout: JSON for scripts, else its summary.
fn report<T: serde::Serialize + std::fmt::Display>(json: bool, r: &T) -> Result<ExitCode> {
    if json {
        println!("{}", serde_json::to_string(r)?);
    } else {
        println!("{r}");
    }
    Ok(ExitCode::SUCCESS)
}

/// Opens a bag, with extra directories of message definitions.
fn open_bag(path: &Path, msg_paths: Vec<PathBuf>) -> Result<Bag> {
    Bag::open_with(path, &OpenOptions { msg_paths })
        .with_context(|| format!("opening {}", path.display()))
}

fn open_dataset(path: &Path) -> Result<Dataset> {
    Dataset::open(path).with_context(|| format!("opening dataset {}", path.display()))
}

/// A recording by name, or by its position in the dataset.
fn find_recording(ds: &Dataset, name: &str) -> Result<usize> {
    if let Some(i) = ds.find(name) {
        return Ok(i);
    }
    match name.parse::<usize>() {
        Ok(i) if i < ds.recordings().len() => Ok(i),
        _ => {
            let names: Vec<&str> = ds
                .recordings()
                .iter()
                .map(|r| r.meta.name.as_str())
                .collect();
            anyhow::bail!(
                "{}: no recording {name} (has: {})",
                ds.path().display(),
                names.join(", ")
            )
        }
    }
}

/// Rows of `width` values, as the JSON outputs print matrices (time-major).
fn rows(v: &[f32], width: usize) -> Vec<Vec<f32>> {
    v.chunks(width).map(<[f32]>::to_vec).collect()
}
