//! `soccerdata replay`: a model run over a recorded bag as if live.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use soccerdata::model::{replay, ReplayOptions};

use super::policy::PolicyArgs;

#[derive(clap::Args)]
pub struct Args {
    #[command(flatten)]
    policy: PolicyArgs,
    bag: PathBuf,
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
    #[arg(long)]
    json: bool,
}

pub fn run(args: Args) -> Result<ExitCode> {
    let profile = args.policy.profile()?;
    let opts = ReplayOptions {
        steps: args.policy.steps,
        seed: args.policy.seed,
        output: args.output,
        max_seconds: args.max_seconds,
        latency_ms: args.latency_ms,
        progress: true,
        msg_paths: args.policy.msg_path,
    };
    let r = replay(&args.policy.model, &args.bag, &profile, &opts)
        .with_context(|| format!("replaying {}", args.bag.display()))?;
    super::report(args.json, &r)
}
