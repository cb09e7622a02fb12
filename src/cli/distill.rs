//! `soccerdata distill`: a trained model distilled into a one-step student.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use soccerdata::model::{distill, DistillOptions};

#[derive(clap::Args)]
pub struct Args {
    teacher: PathBuf,
    dataset: PathBuf,
    #[arg(short, long)]
    output: PathBuf,
    #[arg(long, default_value_t = 2000)]
    max_steps: usize,
    /// DDIM steps of the teacher's targets (default: its config's, 30).
    #[arg(long)]
    teacher_steps: Option<usize>,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    #[arg(long)]
    json: bool,
}

pub fn run(args: Args) -> Result<ExitCode> {
    let opts = DistillOptions {
        max_steps: Some(args.max_steps),
        teacher_steps: args.teacher_steps,
        seed: args.seed,
        progress: true,
    };
    let r = distill(&args.teacher, &args.dataset, &args.output, &opts)
        .with_context(|| format!("distilling {}", args.teacher.display()))?;
    super::report(args.json, &r)
}
