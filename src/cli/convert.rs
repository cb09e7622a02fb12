//! `soccerdata convert`: a dataset copied into the other backend.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use soccerdata::store::{self, Format};

#[derive(clap::Args)]
pub struct Args {
    dataset: PathBuf,
    /// parquet or sqlite.
    #[arg(long)]
    to: Format,
    #[arg(short, long)]
    output: PathBuf,
}

pub fn run(args: Args) -> Result<ExitCode> {
    let src = super::open_dataset(&args.dataset)?;
    let dst = store::create(&args.output, args.to, 90)
        .with_context(|| format!("creating {}", args.output.display()))?;
    let copied = soccerdata::tools::copy_into(&src, dst.as_ref(), false)?;
    println!("{}", serde_json::to_string(&copied)?);
    Ok(ExitCode::SUCCESS)
}
