//! `soccerdata train`: the diffusion policy trained on a dataset.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use soccerdata::model::Config;
use soccerdata::model::{train, TrainOptions};

#[derive(clap::Args)]
pub struct Args {
    dataset: PathBuf,
    /// tiny, default, paper, sd-default, sd-larger, or a JSON config file (fields left out
    /// come from its `base`).
    #[arg(long, default_value = "tiny")]
    config: String,
    /// The model directory.
    #[arg(short, long)]
    output: PathBuf,
    #[arg(long)]
    max_steps: Option<usize>,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Continue from the checkpoint in the output directory.
    #[arg(long)]
    resume: bool,
    /// ImageNet ResNet-18 weights (safetensors, torchvision names) for the image backbone:
    /// where it starts from, or with `"image_backbone": "frozen"` all it ever is (the file
    /// `soccerdata embed` stored the dataset's features with).
    #[arg(long)]
    image_weights: Option<PathBuf>,
    #[arg(long)]
    json: bool,
    /// Train on the first CUDA GPU (built with `--features cuda`).
    #[cfg(feature = "cuda")]
    #[arg(long)]
    gpu: bool,
}

pub fn run(args: Args) -> Result<ExitCode> {
    let config = Config::resolve(&args.config)?;
    let opts = TrainOptions {
        max_steps: args.max_steps,
        seed: args.seed,
        resume: args.resume,
        image_weights: args.image_weights,
        progress: true,
        #[cfg(feature = "cuda")]
        gpu: args.gpu,
    };
    let r = train(&args.dataset, config, &args.output, &opts)
        .with_context(|| format!("training on {}", args.dataset.display()))?;
    super::report(args.json, &r)
}
