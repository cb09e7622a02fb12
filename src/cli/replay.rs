//! `soccerdata replay`: a model run over a recorded bag as if live.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use soccerdata::import::ImportProfile;
use soccerdata::model::{replay, ReplayOptions};

#[derive(clap::Args)]
pub struct Args {
    model: PathBuf,
    bag: PathBuf,
    #[arg(long)]
    profile: String,
    /// DDIM steps for a teacher (a distilled model always uses one).
    #[arg(long)]
    steps: Option<usize>,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Write the executed commands to this MCAP (topic /replay/command).
    #[arg(short, long)]
    output: Option<PathBuf>,
    /// Replay only the first this many seconds.
    #[arg(long)]
    max_seconds: Option<f64>,
    /// Take every inference to last this long instead of its measured time (what a
    /// slower robot CPU would see).
    #[arg(long)]
    latency_ms: Option<f64>,
    #[arg(long = "msg-path")]
    msg_path: Vec<PathBuf>,
    #[arg(long)]
    json: bool,
}

pub fn run(args: Args) -> Result<ExitCode> {
    let profile = ImportProfile::load(&args.profile)?;
    let opts = ReplayOptions {
        msg_paths: args.msg_path,
        steps: args.steps,
        seed: args.seed,
        output: args.output,
        max_seconds: args.max_seconds,
        latency_ms: args.latency_ms,
        progress: true,
    };
    let r = replay(&args.model, &args.bag, &profile, &opts)
        .with_context(|| format!("replaying {}", args.bag.display()))?;
    super::report(args.json, &r)
}
