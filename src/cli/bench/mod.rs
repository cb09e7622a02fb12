//! `soccerdata bench`: figures on stdout, never asserted.

mod data;
mod model;

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::Subcommand;
use soccerdata::model::Config;

use super::report;

#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    what: Bench,
    #[arg(long, global = true)]
    json: bool,
}

#[derive(Subcommand)]
enum Bench {
    /// Decode throughput of a bag next to a bare scan that only decompresses its chunks.
    Read {
        bag: PathBuf,
        #[arg(long, default_value_t = 3)]
        repeat: u32,
    },
    /// Random windows per second, without and with images, one thread and all.
    Windows {
        dataset: PathBuf,
        #[arg(long, default_value_t = 200_000)]
        count: usize,
    },
    /// Import throughput, seconds per recorded minute, peak RSS and output size per format.
    Import {
        bag: PathBuf,
        #[arg(long, default_value = "bit-bots")]
        profile: String,
        #[arg(long, default_value_t = 3)]
        repeat: u32,
        /// Where the benchmark datasets are written.
        #[arg(long, default_value = "target/bench")]
        scratch: PathBuf,
    },
    /// Inference latency: a distilled step with cached frame features, a new frame, the
    /// teacher's DDIM.
    Infer {
        #[arg(long, default_value = "paper")]
        config: String,
        /// Switch images on or off (default: the config's).
        #[arg(long)]
        images: Option<bool>,
        #[arg(long, default_value_t = 100)]
        repeats: usize,
    },
    /// Training steps per second of a model config on synthetic batches.
    Train {
        #[arg(long, default_value = "tiny")]
        config: String,
        #[arg(long, default_value_t = 16)]
        batch: usize,
        /// Switch images on or off (default: the config's).
        #[arg(long)]
        images: Option<bool>,
        #[arg(long, default_value_t = 20)]
        steps: usize,
    },
}

pub fn run(args: Args) -> Result<ExitCode> {
    let json = args.json;
    match args.what {
        Bench::Read { bag, repeat } => {
            let figures = data::read(&bag, repeat)
                .with_context(|| format!("benchmarking {}", bag.display()))?;
            report(json, &figures)
        }
        Bench::Windows { dataset, count } => {
            let figures = data::windows(&dataset, count)
                .with_context(|| format!("benchmarking windows of {}", dataset.display()))?;
            report(json, &figures)
        }
        Bench::Import {
            bag,
            profile,
            repeat,
            scratch,
        } => {
            std::fs::create_dir_all(&scratch)
                .with_context(|| format!("creating {}", scratch.display()))?;
            let exe = std::env::current_exe()?;
            let figures = data::import(&exe, &bag, &profile, repeat, &scratch)
                .with_context(|| format!("benchmarking import of {}", bag.display()))?;
            report(json, &figures)
        }
        Bench::Infer {
            config,
            images,
            repeats,
        } => {
            let config = Config::resolve(&config)?;
            report(json, &model::infer(&config, images, repeats)?)
        }
        Bench::Train {
            config,
            batch,
            images,
            steps,
        } => {
            let config = Config::resolve(&config)?;
            report(json, &model::train(&config, batch, images, steps)?)
        }
    }
}
