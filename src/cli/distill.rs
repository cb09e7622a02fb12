//! `soccerdata distill`: a trained model distilled into a one-step student.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use soccerdata::model::{distill, DistillOptions, DEFAULT_DISTILL_STEPS};

#[derive(clap::Args)]
pub struct Args {
    teacher: PathBuf,
    dataset: PathBuf,
    #[arg(short, long)]
    output: PathBuf,
    #[arg(long, default_value_t = DEFAULT_DISTILL_STEPS)]
    max_steps: usize,
    /// DDIM steps of the teacher's targets (default: its config's, 30).
    #[arg(long)]
    teacher_steps: Option<usize>,
    /// Times each teacher result is trained on (1: a fresh noise draw every step).
    #[arg(long, default_value_t = DistillOptions::default().reuse)]
    reuse: usize,
    /// Peak learning rate (default: the teacher's).
    #[arg(long)]
    lr: Option<f64>,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    #[arg(long)]
    json: bool,
}

pub fn run(args: Args) -> Result<ExitCode> {
    let opts = DistillOptions {
        max_steps: Some(args.max_steps),
        teacher_steps: args.teacher_steps,
        reuse: args.reuse,
        lr: args.lr,
        seed: args.seed,
        progress: true,
        ..DistillOptions::default()
    };
    let r = distill(&args.teacher, &args.dataset, &args.output, &opts)
        .with_context(|| format!("distilling {}", args.teacher.display()))?;
    super::report(args.json, &r)
}
