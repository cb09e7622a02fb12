//! `soccerdata import`: bags into a dataset. Exit 0 when every bag imported (or was already
//! there), 2 when some failed and the others imported.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use soccerdata::import::{self, BagOutcome, ImportOptions, ImportProfile, ImportStatus};
use soccerdata::store::{self, Format};

#[derive(clap::Args)]
pub struct Args {
    /// Bags: .mcap files, .db3 files or rosbag2 directories.
    #[arg(required = true)]
    bags: Vec<PathBuf>,
    /// A shipped profile (bit-bots, generic-ros2) or a profile .toml file.
    #[arg(long)]
    profile: String,
    /// The dataset: a directory (parquet) or a file (sqlite).
    #[arg(short, long)]
    output: PathBuf,
    /// parquet or sqlite.
    #[arg(long, default_value = "parquet")]
    format: Format,
    /// Re-import bags already in the dataset.
    #[arg(long)]
    force: bool,
    /// Import only part K of N of the bag list (1-based), for independent parallel jobs;
    /// `auto` reads K and N from a scheduler's array job (Slurm, Grid Engine, LSF), `auto/N`
    /// only K (PBS, Kubernetes, AWS Batch give no N).
    #[arg(long, value_parser = parse_shard)]
    shard: Option<Shard>,
    #[arg(long, default_value_t = 90)]
    jpeg_quality: u8,
    /// Leave camera frames out.
    #[arg(long)]
    no_images: bool,
    /// Event or location recorded with each recording (e.g. RoboCup2024).
    #[arg(long)]
    location: Option<String>,
    /// Messages older than the newest by more than this are dropped (milliseconds).
    #[arg(long, default_value_t = 500)]
    reorder_window_ms: u64,
    /// A backwards clock jump larger than this splits the recording (milliseconds).
    #[arg(long, default_value_t = 1000)]
    split_jump_ms: u64,
    #[arg(long = "msg-path")]
    msg_path: Vec<PathBuf>,
    #[arg(long)]
    json: bool,
}

#[derive(Debug, Clone, Copy)]
enum Shard {
    Given(usize, usize),
    /// From the array job's environment, N given or not.
    Auto(Option<usize>),
}

fn parse_shard(s: &str) -> Result<Shard, String> {
    if s == "auto" {
        return Ok(Shard::Auto(None));
    }
    let (k, n) = s
        .split_once('/')
        .ok_or("expected K/N (e.g. 2/8), auto or auto/N")?;
    let n: usize = n.parse().map_err(|_| "N is not a number")?;
    if k == "auto" {
        return match n {
            0 => Err("auto/0: need N >= 1".into()),
            n => Ok(Shard::Auto(Some(n))),
        };
    }
    let k: usize = k.parse().map_err(|_| "K is not a number")?;
    if n == 0 || k == 0 || k > n {
        return Err(format!("shard {k}/{n}: need 1 <= K <= N"));
    }
    Ok(Shard::Given(k, n))
}

pub fn run(args: Args) -> Result<ExitCode> {
    let profile = ImportProfile::load(&args.profile)?;
    let options = ImportOptions {
        images: !args.no_images,
        reorder_window_ns: args.reorder_window_ms as i64 * 1_000_000,
        split_jump_ns: args.split_jump_ms as i64 * 1_000_000,
        jpeg_quality: args.jpeg_quality,
        msg_paths: args.msg_path,
        location: args.location,
        // `import_all` spools the ticks beside the dataset.
        tick_spool: None,
    };
    let bags = match args.shard {
        Some(Shard::Given(k, n)) => import::shard(&args.bags, k, n),
        Some(Shard::Auto(count)) => {
            let (k, n) =
                import::array_shard(count, |v| std::env::var(v).ok()).context("--shard auto")?;
            eprintln!("array job: shard {k}/{n}");
            import::shard(&args.bags, k, n)
        }
        None => args.bags,
    };
    let dataset = store::create(&args.output, args.format, args.jpeg_quality)
        .with_context(|| format!("opening dataset {}", args.output.display()))?;
    let progress = indicatif::MultiProgress::new();
    let outcomes = import::import_all(
        &bags,
        &profile,
        &options,
        dataset.as_ref(),
        args.force,
        &progress,
    );
    let count = |s: ImportStatus| outcomes.iter().filter(|o| o.status == s).count();
    if args.json {
        println!("{}", serde_json::to_string_pretty(&outcomes)?);
    } else {
        outcomes.iter().for_each(print_outcome);
        println!(
            "{} imported, {} skipped, {} failed -> {}",
            count(ImportStatus::Imported),
            count(ImportStatus::Skipped),
            count(ImportStatus::Failed),
            args.output.display()
        );
    }
    Ok(if count(ImportStatus::Failed) > 0 {
        ExitCode::from(2)
    } else {
        ExitCode::SUCCESS
    })
}

fn print_outcome(o: &BagOutcome) {
    let reason = o.reason.as_deref().unwrap_or("");
    match o.status {
        ImportStatus::Imported => {
            for r in &o.recordings {
                let rep = &r.report;
                println!(
                    "imported {} -> {}: {:.1} s, {} ticks, {} camera frames: {} kept, {} thinned, IMU from {}, {} reordered, {} late dropped, {} clock jumps",
                    o.bag.display(), r.name, rep.duration_s, r.ticks, rep.input.images, r.frames, rep.frames_thinned, rep.imu_source,
                    rep.anomalies.reordered, rep.anomalies.late_dropped, rep.anomalies.clock_jumps
                );
                for w in &rep.warnings {
                    println!("  warning: {w}");
                }
            }
        }
        ImportStatus::Skipped => println!("skipped {}: {reason}", o.bag.display()),
        ImportStatus::Failed => println!("FAILED {}: {reason}", o.bag.display()),
    }
}
