//! `soccerdata filter`: the standing-still mask, computed, reported and stored.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use soccerdata::still::StillRule;
use soccerdata::tools::{filter, min_still_ticks};

#[derive(clap::Args)]
pub struct Args {
    dataset: PathBuf,
    /// Peak-to-peak radians every joint command must stay under.
    #[arg(long, default_value_t = 0.01)]
    threshold: f64,
    /// Flag only still stretches lasting at least this many seconds.
    #[arg(long, default_value_t = 0.0)]
    min_still: f64,
    #[arg(long, default_value_t = 100)]
    history: usize,
    #[arg(long, default_value_t = 10)]
    target: usize,
    #[arg(long)]
    json: bool,
}

pub fn run(args: Args) -> Result<ExitCode> {
    let rule = StillRule {
        threshold: args.threshold,
        history: args.history,
        target: args.target,
        min_still: min_still_ticks(args.min_still),
    };
    let report = filter(&args.dataset, &rule)
        .with_context(|| format!("filtering {}", args.dataset.display()))?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        println!("{report}; mask stored in {}", args.dataset.display());
    }
    Ok(ExitCode::SUCCESS)
}
