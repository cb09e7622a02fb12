//! `soccerdata bench`: figures on stdout, never asserted.

mod data;
mod model;
mod torch;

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
    /// Our network against a PyTorch implementation of it (bench/torch_reference.py)
    /// loading our weights: outputs compared for every preset, then each row of the
    /// SoccerDiffusion-shape table timed on both sides in alternating rounds.
    VsTorch {
        /// A Python with torch, numpy and safetensors (`bench/vs-torch` makes one).
        #[arg(long, default_value = "python3")]
        python: PathBuf,
        /// Timed rounds per row, after one warm-up round.
        #[arg(long, default_value_t = 3)]
        rounds: usize,
        /// Time only these rows (repeatable).
        #[arg(long, value_parser = clap::builder::PossibleValuesParser::new(torch::row_ids()))]
        only: Vec<String>,
        /// Compare the outputs only; no timing.
        #[arg(long)]
        check_only: bool,
        /// Threads on each side (ours: rayon's pool; PyTorch: set_num_threads).
        #[arg(long, default_value_t = 2)]
        threads: usize,
        /// Where the models and inputs are written.
        #[arg(long, default_value = "target/bench/vs-torch")]
        scratch: PathBuf,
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
        Bench::VsTorch {
            python,
            rounds,
            only,
            check_only,
            threads,
            scratch,
        } => {
            // The pool is built here unless something already built it; the figures say
            // which count ran.
            let _ = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build_global();
            let options = torch::Options {
                python,
                scratch,
                rounds,
                only,
                check_only,
                threads: rayon::current_num_threads(),
            };
            let figures = torch::run(&options)?;
            report(json, &figures)?;
            if figures.passed() {
                Ok(ExitCode::SUCCESS)
            } else {
                anyhow::bail!("the PyTorch reference's outputs differ from ours")
            }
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
