//! `soccerdata convert`: a dataset copied into the other backend, or exported as a
//! LeRobotDataset v3.0 (`docs/lerobot.md`).

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use soccerdata::lerobot::{self, ExportOptions, VideoOptions};
use soccerdata::store::{self, Format};

#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum Target {
    Parquet,
    Sqlite,
    /// A LeRobotDataset v3.0 directory.
    Lerobot,
}

#[derive(clap::Args)]
pub struct Args {
    dataset: PathBuf,
    #[arg(long, value_enum)]
    to: Target,
    #[arg(short, long)]
    output: PathBuf,
    /// lerobot: replace a non-empty output directory (once the new export is complete).
    #[arg(long)]
    force: bool,
    /// lerobot: the H.264 quantiser, 0 (best) to 51 (`docs/lerobot.md` has its PSNR).
    #[arg(long, value_parser = clap::value_parser!(u8).range(0..=51))]
    qp: Option<u8>,
    /// lerobot: the report as JSON (parquet and sqlite always report JSON).
    #[arg(long)]
    json: bool,
}

pub fn run(args: Args) -> Result<ExitCode> {
    let format = match args.to {
        Target::Parquet => Format::Parquet,
        Target::Sqlite => Format::Sqlite,
        Target::Lerobot => return run_lerobot(args),
    };
    if args.force || args.qp.is_some() || args.json {
        bail!("--force, --qp and --json apply to --to lerobot only");
    }
    let src = super::open_dataset(&args.dataset)?;
    let dst = store::create(&args.output, format, 90)
        .with_context(|| format!("creating {}", args.output.display()))?;
    let copied = soccerdata::tools::copy_into(&src, dst.as_ref(), false)?;
    println!("{}", serde_json::to_string(&copied)?);
    Ok(ExitCode::SUCCESS)
}

fn run_lerobot(args: Args) -> Result<ExitCode> {
    let ds = super::open_dataset(&args.dataset)?;
    let mut video = VideoOptions::default();
    if let Some(qp) = args.qp {
        video.qp = qp;
    }
    let options = ExportOptions {
        force: args.force,
        video,
    };
    let rows: u64 = ds.recordings().iter().map(|r| r.ticks.len() as u64).sum();
    let bar = soccerdata::model::progress(true, rows, "exporting", "rows");
    let report = lerobot::export(&ds, &args.output, &options, &bar)
        .with_context(|| format!("exporting {} to LeRobot", args.dataset.display()))?;
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
        return Ok(ExitCode::SUCCESS);
    }
    let mib = |b: u64| b as f64 / (1 << 20) as f64;
    println!(
        "wrote a LeRobot {} dataset to {}: {} episodes, {} rows at 50 Hz, {} tasks",
        lerobot::CODEBASE_VERSION,
        report.path.display(),
        report.episodes,
        report.frames,
        report.tasks,
    );
    match &report.video {
        Some(codec) => println!(
            "  camera: {} ({} camera frames, {} rows before the first frame shown black)",
            codec, report.camera_frames, report.black_frames
        ),
        None => println!("  camera: none (the dataset has no frames)"),
    }
    println!(
        "  {:.1} MiB (data {:.1}, video {:.1}, meta {:.2}) in {:.1} s, {:.0} rows/s",
        mib(report.bytes()),
        mib(report.data_bytes),
        mib(report.video_bytes),
        mib(report.meta_bytes),
        report.seconds,
        report.frames as f64 / report.seconds.max(1e-9)
    );
    for s in &report.skipped {
        println!("  skipped {s}");
    }
    Ok(ExitCode::SUCCESS)
}
