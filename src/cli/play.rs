//! `soccerdata play`: a bag published over ROS 2 in real time.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use soccerdata::ros2::{play, PlayOptions};

#[derive(clap::Args)]
pub struct Args {
    bag: PathBuf,
    #[arg(long, default_value_t = 0)]
    domain_id: u16,
    /// Playback speed (2 plays twice as fast).
    #[arg(long, default_value_t = 1.0)]
    rate: f64,
    /// Only this topic (repeat for more; default all).
    #[arg(long = "topic")]
    topics: Vec<String>,
    /// Not this topic (repeat for more).
    #[arg(long = "exclude")]
    exclude: Vec<String>,
    /// Stop after this many seconds of the recording.
    #[arg(long)]
    duration: Option<f64>,
    /// Wait until this topic has a subscriber before playing (repeat for more).
    #[arg(long = "wait-for")]
    wait_for: Vec<String>,
    /// Publish the recording's time on /clock at this rate (Hz), for --use-sim-time.
    #[arg(long)]
    clock: Option<f64>,
    #[arg(long = "msg-path")]
    msg_path: Vec<PathBuf>,
    #[arg(long)]
    json: bool,
}

pub fn run(args: Args) -> Result<ExitCode> {
    let opts = PlayOptions {
        domain_id: args.domain_id,
        rate: args.rate,
        topics: args.topics,
        exclude: args.exclude,
        duration: args.duration,
        wait_for: args.wait_for,
        clock_hz: args.clock,
        msg_paths: args.msg_path,
    };
    let r = play(&args.bag, &opts, super::stop_on_ctrl_c())
        .with_context(|| format!("playing {}", args.bag.display()))?;
    super::report(args.json, &r)
}
