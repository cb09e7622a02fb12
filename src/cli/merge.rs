//! `soccerdata merge`: many datasets (e.g. the shards of `import --shard`) into one.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use soccerdata::store::{self, Format};

#[derive(clap::Args)]
pub struct Args {
    #[arg(required = true)]
    datasets: Vec<PathBuf>,
    #[arg(short, long)]
    output: PathBuf,
    /// parquet or sqlite.
    #[arg(long, default_value = "parquet")]
    format: Format,
}

pub fn run(args: Args) -> Result<ExitCode> {
    let dst = store::create(&args.output, args.format, 90)
        .with_context(|| format!("creating {}", args.output.display()))?;
    for d in &args.datasets {
        let src = super::open_dataset(d)?;
        for c in soccerdata::tools::copy_into(&src, dst.as_ref(), false)? {
            println!("{} {} from {}", c.status, c.name, d.display());
        }
    }
    Ok(ExitCode::SUCCESS)
}
