//! `soccerdata export`: one recording back to a ROS 2 MCAP, with a viewer layout beside it.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};

#[derive(clap::Args)]
pub struct Args {
    dataset: PathBuf,
    #[arg(long)]
    recording: String,
    #[arg(short, long)]
    output: PathBuf,
}

pub fn run(args: Args) -> Result<ExitCode> {
    let ds = super::open_dataset(&args.dataset)?;
    let r = super::find_recording(&ds, &args.recording)?;
    let n = soccerdata::tools::export(&ds, r, &args.output)
        .with_context(|| format!("exporting to {}", args.output.display()))?;
    println!(
        "wrote {n} messages to {} and a Foxglove/Lichtblick layout to {}",
        args.output.display(),
        soccerdata::tools::layout_path(&args.output).display()
    );
    Ok(ExitCode::SUCCESS)
}
