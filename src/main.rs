//! The `soccerdata` command line: argument parsing and output only; the work is in the library.

use std::io::Write;
use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand, ValueEnum};
use soccerdata::bag::{Bag, BytesAs, Filter, Flow, OpenOptions};

#[derive(Parser)]
#[command(
    name = "soccerdata",
    version,
    about = "ROS 2 robot-soccer recordings: read, import, train"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Topics, types, counts, rates, time range and compression of a bag.
    Info {
        /// An .mcap file, a .db3 file or a rosbag2 directory.
        bag: PathBuf,
        #[arg(long)]
        json: bool,
        /// Directories of .msg files for bags that carry no definitions (.db3).
        #[arg(long = "msg-path")]
        msg_path: Vec<PathBuf>,
    },
    /// Every message decoded, one JSON object a line, in file order.
    Cat {
        bag: PathBuf,
        #[arg(long)]
        topic: Vec<String>,
        #[arg(long)]
        limit: Option<u64>,
        /// Accepted for symmetry with other commands: output is always JSON lines.
        #[arg(long)]
        json: bool,
        /// How uint8[] payloads are printed.
        #[arg(long, value_enum, default_value_t = BytesArg::Digest)]
        bytes: BytesArg,
        #[arg(long = "msg-path")]
        msg_path: Vec<PathBuf>,
    },
    /// Imports bags into a dataset: causally resampled, Parquet shards or SQLite.
    Import(ImportArgs),
    /// One training window as JSON (and optionally as a picture).
    Window {
        dataset: PathBuf,
        /// Recording name (or its position in the dataset).
        #[arg(long)]
        recording: String,
        /// Window index (the tick of "now" is index x stride).
        #[arg(long)]
        index: usize,
        #[arg(long)]
        json: bool,
        /// Also write a picture of the window.
        #[arg(long)]
        png: Option<PathBuf>,
        #[arg(long, default_value_t = 100)]
        history: usize,
        #[arg(long, default_value_t = 10)]
        target: usize,
        #[arg(long, default_value_t = 1)]
        stride: usize,
        #[arg(long, value_enum, default_value_t = soccerdata::window::Padding::Zeros)]
        padding: soccerdata::window::Padding,
        #[arg(long, value_enum, default_value_t = soccerdata::window::OrientationRep::Quaternion)]
        orientation: soccerdata::window::OrientationRep,
    },
    /// The paper's Table 1 for a dataset, per team and event, per recording; an HTML report.
    Stats {
        dataset: PathBuf,
        #[arg(long)]
        json: bool,
        /// Also write a self-contained HTML report with plots.
        #[arg(long)]
        html: Option<PathBuf>,
    },
    /// Finds standing-still windows, reports them and stores the mask in the dataset.
    Filter {
        dataset: PathBuf,
        /// Peak-to-peak radians every joint command must stay under.
        #[arg(long, default_value_t = 0.01)]
        threshold: f64,
        /// Flag only still stretches lasting at least this many seconds.
        #[arg(long, default_value_t = 0.0)]
        min_still: f64,
        #[arg(long, default_value_t = 100)]
        history: usize,
        #[arg(long, default_value_t = 10)]
        target: usize,
        #[arg(long)]
        json: bool,
    },
    /// Copies a dataset into the other backend.
    Convert {
        dataset: PathBuf,
        #[arg(long, value_enum)]
        to: soccerdata::store::Format,
        #[arg(short, long)]
        output: PathBuf,
    },
    /// Merges datasets (e.g. the shards of `import --shard`) into one.
    Merge {
        #[arg(required = true)]
        datasets: Vec<PathBuf>,
        #[arg(short, long)]
        output: PathBuf,
        #[arg(long, value_enum, default_value_t = soccerdata::store::Format::Parquet)]
        format: soccerdata::store::Format,
    },
    /// Writes one recording back to a ROS 2 MCAP.
    Export {
        dataset: PathBuf,
        #[arg(long)]
        recording: String,
        #[arg(short, long)]
        output: PathBuf,
    },
    /// Writes a deterministic Bit-Bots-shaped bag (for tests, benchmarks and the sample).
    Fixture(soccerdata::synth::FixtureArgs),
    /// Trains the diffusion policy on a dataset (DDPM, AdamW, checkpoints in MODEL_DIR).
    Train {
        dataset: PathBuf,
        /// tiny, default, paper, or a JSON config file (fields left out come from its `base`).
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
        /// ImageNet ResNet-18 weights (safetensors, torchvision names) for the image backbone.
        #[arg(long)]
        image_weights: Option<PathBuf>,
        #[arg(long)]
        json: bool,
    },
    /// A sampled trajectory for one window, next to the recorded target.
    Sample {
        model: PathBuf,
        dataset: PathBuf,
        #[arg(long)]
        recording: String,
        /// Window index (the tick of "now" is index x stride, stride 1).
        #[arg(long)]
        index: usize,
        /// DDIM steps (default: the model's; a distilled model always uses one).
        #[arg(long)]
        steps: Option<usize>,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Draw this many samples of the window, each from its own noise, and report how
        /// they group into modes (`samples` and `modes` in the JSON).
        #[arg(long, default_value_t = 1)]
        samples: usize,
        #[arg(long)]
        json: bool,
        /// Also plot trajectory and target per joint.
        #[arg(long)]
        png: Option<PathBuf>,
    },
    /// Distills a trained model into a one-step student (encoders frozen, decoder trained
    /// to reproduce the teacher's deterministic DDIM from the same noise).
    Distill {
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
    },
    /// Runs a model over a recorded bag as if live: latency per step and the error of the
    /// executed (delay-compensated) commands against the recorded ones.
    Replay {
        model: PathBuf,
        bag: PathBuf,
        #[arg(long)]
        profile: String,
        /// DDIM steps for a teacher (a distilled model always uses one).
        #[arg(long)]
        steps: Option<usize>,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Write the executed commands to this MCAP (topic /replay/command).
        #[arg(short, long)]
        output: Option<PathBuf>,
        /// Replay only the first this many seconds.
        #[arg(long)]
        max_seconds: Option<f64>,
        /// Take every inference to last this long instead of its measured time (what a
        /// slower robot CPU would see).
        #[arg(long)]
        latency_ms: Option<f64>,
        #[arg(long = "msg-path")]
        msg_path: Vec<PathBuf>,
        #[arg(long)]
        json: bool,
    },
    /// Benchmarks (figures on stdout, never asserted).
    Bench {
        #[command(subcommand)]
        what: BenchCommand,
    },
}

#[derive(clap::Args)]
struct ImportArgs {
    /// Bags: .mcap files, .db3 files or rosbag2 directories.
    #[arg(required = true)]
    bags: Vec<PathBuf>,
    /// A shipped profile (bit-bots, generic-ros2) or a profile .toml file.
    #[arg(long)]
    profile: String,
    /// The dataset: a directory (parquet) or a file (sqlite).
    #[arg(short, long)]
    output: PathBuf,
    #[arg(long, value_enum, default_value_t = soccerdata::store::Format::Parquet)]
    format: soccerdata::store::Format,
    /// Re-import bags already in the dataset.
    #[arg(long)]
    force: bool,
    /// Import only part K of N of the bag list (1-based), for independent parallel jobs.
    #[arg(long, value_parser = parse_shard)]
    shard: Option<(usize, usize)>,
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

fn parse_shard(s: &str) -> Result<(usize, usize), String> {
    let (k, n) = s.split_once('/').ok_or("expected K/N, e.g. 2/8")?;
    let k: usize = k.parse().map_err(|_| "K is not a number")?;
    let n: usize = n.parse().map_err(|_| "N is not a number")?;
    if n == 0 || k == 0 || k > n {
        return Err(format!("shard {k}/{n}: need 1 <= K <= N"));
    }
    Ok((k, n))
}

#[derive(Subcommand)]
enum BenchCommand {
    /// Decode throughput of a bag next to a bare scan that only decompresses its chunks.
    Read {
        bag: PathBuf,
        #[arg(long, default_value_t = 3)]
        repeat: u32,
        #[arg(long)]
        json: bool,
    },
    /// Random windows per second, without and with images, one thread and all.
    Windows {
        dataset: PathBuf,
        #[arg(long, default_value_t = 200_000)]
        count: usize,
        #[arg(long)]
        json: bool,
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
        #[arg(long)]
        json: bool,
    },
    /// Inference latency: a distilled step with cached frame features, a new frame, the
    /// teacher's DDIM.
    Infer {
        #[arg(long, default_value = "paper")]
        config: String,
        #[arg(long)]
        images: Option<bool>,
        #[arg(long, default_value_t = 100)]
        repeats: usize,
        #[arg(long)]
        json: bool,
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
        #[arg(long)]
        json: bool,
    },
}

#[derive(Clone, Copy, ValueEnum)]
enum BytesArg {
    Digest,
    Base64,
}

fn main() {
    // Die quietly on a closed pipe (`soccerdata cat ... | head`), like other Unix tools.
    // SAFETY: restoring the default disposition of one signal before any thread starts.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn")),
        )
        .with_target(false)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .init();
    // Usage errors exit 1 (clap's own default is 2, which our contract gives to partial imports).
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => {
            let code = if e.use_stderr() { 1 } else { 0 };
            let _ = e.print();
            std::process::exit(code);
        }
    };
    match run(cli) {
        Ok(code) => std::process::exit(code),
        Err(e) => {
            eprintln!("error: {}", chain(&e));
            std::process::exit(1);
        }
    }
}

/// The error and its causes, each said once (our errors already quote their source).
fn chain(e: &anyhow::Error) -> String {
    let mut out = String::new();
    for cause in e.chain() {
        let text = cause.to_string();
        if !out.contains(&text) {
            if !out.is_empty() {
                out.push_str(": ");
            }
            out.push_str(&text);
        }
    }
    out
}

fn run(cli: Cli) -> Result<i32> {
    match cli.command {
        Command::Info {
            bag,
            json,
            msg_path,
        } => info(bag, json, msg_path),
        Command::Cat {
            bag,
            topic,
            limit,
            json: _,
            bytes,
            msg_path,
        } => cat(bag, topic, limit, bytes, msg_path),
        Command::Import(args) => import(args),
        Command::Window {
            dataset,
            recording,
            index,
            json: _,
            png,
            history,
            target,
            stride,
            padding,
            orientation,
        } => {
            let spec = soccerdata::window::WindowSpec {
                history,
                target,
                stride,
                padding,
                orientation,
                images: png.is_some(),
                ..Default::default()
            };
            window(dataset, &recording, index, spec, png)
        }
        Command::Stats {
            dataset,
            json,
            html,
        } => stats(dataset, json, html),
        Command::Filter {
            dataset,
            threshold,
            min_still,
            history,
            target,
            json,
        } => filter(dataset, threshold, min_still, history, target, json),
        Command::Convert {
            dataset,
            to,
            output,
        } => {
            let src = open_dataset(&dataset)?;
            let dst = soccerdata::store::create(&output, to, 90)
                .with_context(|| format!("creating {}", output.display()))?;
            let copied = soccerdata::tools::convert::copy_into(&src, dst.as_ref(), false)?;
            println!("{}", serde_json::to_string(&copied)?);
            Ok(0)
        }
        Command::Merge {
            datasets,
            output,
            format,
        } => {
            let dst = soccerdata::store::create(&output, format, 90)
                .with_context(|| format!("creating {}", output.display()))?;
            for d in &datasets {
                let src = open_dataset(d)?;
                for c in soccerdata::tools::convert::copy_into(&src, dst.as_ref(), false)? {
                    println!("{} {} from {}", c.status, c.name, d.display());
                }
            }
            Ok(0)
        }
        Command::Export {
            dataset,
            recording,
            output,
        } => {
            let ds = open_dataset(&dataset)?;
            let r = find_recording(&ds, &recording)?;
            let n = soccerdata::tools::export::export(&ds, r, &output)
                .with_context(|| format!("exporting to {}", output.display()))?;
            println!("wrote {n} messages to {}", output.display());
            Ok(0)
        }
        Command::Fixture(args) => {
            let report = soccerdata::synth::write_fixture(&args)
                .with_context(|| format!("writing {}", args.output.display()))?;
            println!("{report}");
            Ok(0)
        }
        Command::Train {
            dataset,
            config,
            output,
            max_steps,
            seed,
            resume,
            image_weights,
            json,
        } => train(
            dataset,
            &config,
            output,
            max_steps,
            seed,
            resume,
            image_weights,
            json,
        ),
        Command::Sample {
            model,
            dataset,
            recording,
            index,
            steps,
            seed,
            samples,
            json: _,
            png,
        } => sample(model, dataset, &recording, index, steps, seed, samples, png),
        Command::Distill {
            teacher,
            dataset,
            output,
            max_steps,
            teacher_steps,
            seed,
            json,
        } => {
            let opts = soccerdata::model::distill::DistillOptions {
                max_steps: Some(max_steps),
                teacher_steps,
                seed,
                progress: true,
            };
            let r = soccerdata::model::distill::distill(&teacher, &dataset, &output, &opts)
                .with_context(|| format!("distilling {}", teacher.display()))?;
            report(json, &r)
        }
        Command::Replay {
            model,
            bag,
            profile,
            steps,
            seed,
            output,
            max_seconds,
            latency_ms,
            msg_path,
            json,
        } => {
            let profile = soccerdata::import::ImportProfile::load(&profile)?;
            let opts = soccerdata::model::replay::ReplayOptions {
                msg_paths: msg_path,
                steps,
                seed,
                output,
                max_seconds,
                latency_ms,
                progress: true,
            };
            let r = soccerdata::model::replay::replay(&model, &bag, &profile, &opts)
                .with_context(|| format!("replaying {}", bag.display()))?;
            report(json, &r)
        }
        Command::Bench { what } => match what {
            BenchCommand::Read { bag, repeat, json } => {
                let figures = soccerdata::bench::read(&bag, repeat)
                    .with_context(|| format!("benchmarking {}", bag.display()))?;
                report(json, &figures)
            }
            BenchCommand::Windows {
                dataset,
                count,
                json,
            } => {
                let figures = soccerdata::bench::windows(&dataset, count)
                    .with_context(|| format!("benchmarking windows of {}", dataset.display()))?;
                report(json, &figures)
            }
            BenchCommand::Train {
                config,
                batch,
                images,
                steps,
                json,
            } => {
                let config = soccerdata::model::Config::resolve(&config)?;
                let figures = soccerdata::model::bench::train(&config, batch, images, steps)?;
                report(json, &figures)
            }
            BenchCommand::Infer {
                config,
                images,
                repeats,
                json,
            } => {
                let config = soccerdata::model::Config::resolve(&config)?;
                let figures = soccerdata::model::bench::infer(&config, images, repeats)?;
                report(json, &figures)
            }
            BenchCommand::Import {
                bag,
                profile,
                repeat,
                scratch,
                json,
            } => {
                std::fs::create_dir_all(&scratch)?;
                let exe = std::env::current_exe()?;
                let figures = soccerdata::bench::import(&exe, &bag, &profile, repeat, &scratch)
                    .with_context(|| format!("benchmarking import of {}", bag.display()))?;
                report(json, &figures)
            }
        },
    }
}

fn open(path: &PathBuf, msg_paths: Vec<PathBuf>) -> Result<Bag> {
    Bag::open_with(path, &OpenOptions { msg_paths })
        .with_context(|| format!("opening {}", path.display()))
}

fn info(path: PathBuf, json: bool, msg_paths: Vec<PathBuf>) -> Result<i32> {
    let bag = open(&path, msg_paths)?;
    let (start, end) = bag.time_range().unwrap_or((0, 0));
    let seconds = (end.saturating_sub(start)) as f64 / 1e9;
    let rate = |count: u64| {
        if seconds > 0.0 {
            count as f64 / seconds
        } else {
            0.0
        }
    };
    if json {
        let topics: Vec<_> = bag
            .topics()
            .iter()
            .map(|t| {
                serde_json::json!({
                    "topic": t.name,
                    "type": t.type_name,
                    "count": t.count,
                    "rate_hz": rate(t.count),
                    "decodable": t.decoder.is_ok(),
                })
            })
            .collect();
        let out = serde_json::json!({
            "path": bag.path(),
            "files": bag.files(),
            "size_bytes": bag.size(),
            "compression": bag.compression(),
            "start_ns": bag.time_range().map(|r| r.0),
            "end_ns": bag.time_range().map(|r| r.1),
            "duration_s": seconds,
            "messages": bag.topics().iter().map(|t| t.count).sum::<u64>(),
            "topics": topics,
            "warnings": bag.warnings(),
        });
        println!("{}", serde_json::to_string_pretty(&out)?);
        return Ok(0);
    }
    let mut out = std::io::stdout().lock();
    writeln!(out, "path:        {}", bag.path().display())?;
    for f in bag.files() {
        writeln!(out, "file:        {}", f.display())?;
    }
    writeln!(out, "size:        {:.1} MB", bag.size() as f64 / 1e6)?;
    writeln!(out, "compression: {}", bag.compression().join(", "))?;
    writeln!(out, "start:       {start} ns")?;
    writeln!(out, "end:         {end} ns")?;
    writeln!(out, "duration:    {seconds:.3} s")?;
    writeln!(
        out,
        "messages:    {}",
        bag.topics().iter().map(|t| t.count).sum::<u64>()
    )?;
    writeln!(out, "topics:")?;
    let width = bag.topics().iter().map(|t| t.name.len()).max().unwrap_or(0);
    for t in bag.topics() {
        let note = if t.decoder.is_ok() {
            ""
        } else {
            "  (not decodable)"
        };
        writeln!(
            out,
            "  {:width$}  {:>8} msgs  {:>8.1} Hz  {}{note}",
            t.name,
            t.count,
            rate(t.count),
            t.type_name
        )?;
    }
    Ok(0)
}

fn cat(
    path: PathBuf,
    topics: Vec<String>,
    limit: Option<u64>,
    bytes: BytesArg,
    msg_paths: Vec<PathBuf>,
) -> Result<i32> {
    let bag = open(&path, msg_paths)?;
    for t in &topics {
        match bag.topic(t) {
            None => anyhow::bail!("{}: no topic {t}", path.display()),
            Some(topic) => {
                if let Err(why) = &topic.decoder {
                    anyhow::bail!(
                        "{}: topic {t} ({}) cannot be decoded: {why}",
                        path.display(),
                        topic.type_name
                    );
                }
            }
        }
    }
    let filter = Filter {
        topics: (!topics.is_empty()).then_some(topics),
        ..Filter::default()
    };
    let bytes = match bytes {
        BytesArg::Digest => BytesAs::Digest,
        BytesArg::Base64 => BytesAs::Base64,
    };
    let mut out = std::io::BufWriter::new(std::io::stdout().lock());
    let mut n = 0u64;
    bag.read(&filter, |msg| -> Result<Flow> {
        if limit.is_some_and(|l| n >= l) {
            return Ok(Flow::Stop);
        }
        let value = msg.decode()?;
        let line = serde_json::json!({
            "topic": msg.topic.name,
            "schema": msg.topic.type_name,
            "log_time": msg.log_time,
            "publish_time": msg.publish_time,
            "sequence": msg.sequence,
            "msg": value.to_json(bytes),
        });
        serde_json::to_writer(&mut out, &line)?;
        out.write_all(b"\n")?;
        n += 1;
        Ok(Flow::Continue)
    })?;
    out.flush()?;
    Ok(0)
}

fn import(args: ImportArgs) -> Result<i32> {
    use soccerdata::import::{batch, ImportOptions, ImportProfile};
    let profile = ImportProfile::load(&args.profile)?;
    let options = ImportOptions {
        images: !args.no_images,
        reorder_window_ns: args.reorder_window_ms as i64 * 1_000_000,
        split_jump_ns: args.split_jump_ms as i64 * 1_000_000,
        jpeg_quality: args.jpeg_quality,
        msg_paths: args.msg_path.clone(),
        location: args.location.clone(),
    };
    let bags = match args.shard {
        Some((k, n)) => batch::shard(&args.bags, k, n),
        None => args.bags.clone(),
    };
    let store = soccerdata::store::create(&args.output, args.format, args.jpeg_quality)
        .with_context(|| format!("opening dataset {}", args.output.display()))?;
    let progress = indicatif::MultiProgress::new();
    let outcomes = batch::import_all(
        &bags,
        &profile,
        &options,
        store.as_ref(),
        args.force,
        &progress,
    );
    let failed = outcomes.iter().filter(|o| o.status == "failed").count();
    if args.json {
        println!("{}", serde_json::to_string_pretty(&outcomes)?);
    } else {
        for o in &outcomes {
            match o.status {
                "imported" => {
                    for r in &o.recordings {
                        let rep = &r.report;
                        println!(
                            "imported {} -> {}: {:.1} s, {} ticks, {} frames, IMU from {}, {} reordered, {} late dropped, {} clock jumps",
                            o.bag.display(), r.name, rep.duration_s, r.ticks, r.frames, rep.imu_source,
                            rep.anomalies.reordered, rep.anomalies.late_dropped, rep.anomalies.clock_jumps
                        );
                        for w in &rep.warnings {
                            println!("  warning: {w}");
                        }
                    }
                }
                "skipped" => println!(
                    "skipped {}: {}",
                    o.bag.display(),
                    o.reason.as_deref().unwrap_or("")
                ),
                _ => println!(
                    "FAILED {}: {}",
                    o.bag.display(),
                    o.reason.as_deref().unwrap_or("")
                ),
            }
        }
        println!(
            "{} imported, {} skipped, {} failed -> {}",
            outcomes.iter().filter(|o| o.status == "imported").count(),
            outcomes.iter().filter(|o| o.status == "skipped").count(),
            failed,
            args.output.display()
        );
    }
    Ok(if failed > 0 { 2 } else { 0 })
}

fn open_dataset(path: &std::path::Path) -> Result<soccerdata::store::dataset::Dataset> {
    soccerdata::store::dataset::Dataset::open(path)
        .with_context(|| format!("opening dataset {}", path.display()))
}

fn find_recording(ds: &soccerdata::store::dataset::Dataset, name: &str) -> Result<usize> {
    if let Some(i) = ds.find(name) {
        return Ok(i);
    }
    match name.parse::<usize>() {
        Ok(i) if i < ds.recordings().len() => Ok(i),
        _ => {
            let names: Vec<&str> = ds
                .recordings()
                .iter()
                .map(|r| r.meta.name.as_str())
                .collect();
            anyhow::bail!(
                "{}: no recording {name} (has: {})",
                ds.path().display(),
                names.join(", ")
            )
        }
    }
}

fn window(
    dataset: PathBuf,
    recording: &str,
    index: usize,
    spec: soccerdata::window::WindowSpec,
    png: Option<PathBuf>,
) -> Result<i32> {
    let ds = std::sync::Arc::new(open_dataset(&dataset)?);
    let r = find_recording(&ds, recording)?;
    let windows = soccerdata::window::Windows::new(ds.clone(), spec.clone())?;
    let tick = index * spec.stride;
    let w = windows.window(r, tick)?;
    let rows = |v: &[f32], width: usize| -> Vec<Vec<f32>> {
        v.chunks(width).map(|c| c.to_vec()).collect()
    };
    let dims = spec.orientation.dims();
    let out = serde_json::json!({
        "recording": ds.recordings()[r].meta.name,
        "index": index,
        "tick": tick,
        "tick_time_ns": w.tick_time_ns,
        "joint_names": soccerdata::joints::CANONICAL_JOINTS,
        "joint_state": rows(&w.joint_state, soccerdata::joints::JOINTS),
        "joint_command_history": rows(&w.joint_command_history, soccerdata::joints::JOINTS),
        "rotation": rows(&w.rotation, dims),
        "game_state": w.game_state.as_str(),
        "image_times_ns": w.image_times_ns,
        "target": rows(&w.target, soccerdata::joints::JOINTS),
        "pad": w.pad,
    });
    println!("{}", serde_json::to_string(&out)?);
    if let Some(png) = png {
        let img = soccerdata::tools::window_png::render(&w, &spec);
        img.save(&png)
            .with_context(|| format!("writing {}", png.display()))?;
    }
    Ok(0)
}

#[allow(clippy::too_many_arguments)]
fn train(
    dataset: PathBuf,
    config: &str,
    output: PathBuf,
    max_steps: Option<usize>,
    seed: u64,
    resume: bool,
    image_weights: Option<PathBuf>,
    json: bool,
) -> Result<i32> {
    let config = soccerdata::model::Config::resolve(config)?;
    let opts = soccerdata::model::train::TrainOptions {
        max_steps,
        seed,
        resume,
        image_weights,
        progress: true,
    };
    let r = soccerdata::model::train::train(&dataset, config, &output, &opts)
        .with_context(|| format!("training on {}", dataset.display()))?;
    report(json, &r)
}

/// A result on stdout: JSON for scripts, else its one-line summary.
fn report<T: serde::Serialize + std::fmt::Display>(json: bool, r: &T) -> Result<i32> {
    if json {
        println!("{}", serde_json::to_string(r)?);
    } else {
        println!("{r}");
    }
    Ok(0)
}

#[allow(clippy::too_many_arguments)]
fn sample(
    model: PathBuf,
    dataset: PathBuf,
    recording: &str,
    index: usize,
    steps: Option<usize>,
    seed: u64,
    samples: usize,
    png: Option<PathBuf>,
) -> Result<i32> {
    let device = soccerdata::model::cpu();
    let trained = soccerdata::model::Trained::load(&model, &device)
        .with_context(|| format!("loading model {}", model.display()))?;
    let ds = std::sync::Arc::new(open_dataset(&dataset)?);
    let r = find_recording(&ds, recording)?;
    let mut spec = trained.config.window_spec();
    spec.stride = 1;
    spec.skip_still = false;
    let windows = soccerdata::window::Windows::new(ds.clone(), spec)?;
    let w = windows.window(r, index)?;
    let drawn = trained.samples_of(&w, samples, steps, seed, &device);
    let per = trained.config.model.target * soccerdata::joints::JOINTS;
    let trajectory = drawn[..per.min(drawn.len())].to_vec();
    let target: Vec<f32> = w
        .target
        .iter()
        .map(|&a| soccerdata::model::sample::wrap_angle(a))
        .collect();
    let rows = |v: &[f32]| -> Vec<Vec<f32>> {
        v.chunks(soccerdata::joints::JOINTS)
            .map(|c| c.to_vec())
            .collect()
    };
    let mut out = serde_json::json!({
        "recording": ds.recordings()[r].meta.name,
        "index": index,
        "tick_time_ns": w.tick_time_ns,
        "steps": trained.steps_for(steps),
        "joint_names": soccerdata::joints::CANONICAL_JOINTS,
        "trajectory": rows(&trajectory),
        "target": rows(&target),
        "mse": soccerdata::model::sample::mse(&trajectory, &target),
    });
    if samples > 1 {
        let modes = soccerdata::model::modes::modes(&drawn, per);
        eprintln!("{samples} samples: {modes}");
        out["samples"] = drawn.chunks(per).map(rows).collect();
        out["modes"] = serde_json::to_value(&modes)?;
    }
    println!("{}", serde_json::to_string(&out)?);
    if let Some(png) = png {
        soccerdata::model::plot::trajectories(&trajectory, &target)
            .save(&png)
            .with_context(|| format!("writing {}", png.display()))?;
    }
    Ok(0)
}

fn stats(dataset: PathBuf, json: bool, html: Option<PathBuf>) -> Result<i32> {
    let ds = open_dataset(&dataset)?;
    let stats = soccerdata::tools::stats::compute(&ds);
    if json {
        println!("{}", serde_json::to_string_pretty(&stats)?);
    } else {
        print!("{}", stats.dataset.text("dataset"));
        for (k, t) in &stats.by_team {
            print!("{}", t.text(&format!("team {k}")));
        }
        for (k, t) in &stats.by_event {
            print!("{}", t.text(&format!("event {k}")));
        }
        for r in &stats.recordings {
            println!(
                "  {}: {:.2} min, {} frames, {:.1}% still",
                r.name,
                r.minutes,
                r.samples.image,
                100.0 * r.still_share
            );
        }
    }
    if let Some(path) = html {
        let page = soccerdata::tools::report::html(&ds, &stats);
        soccerdata::store::write_atomic(&path, page.as_bytes())?;
        eprintln!("wrote {}", path.display());
    }
    Ok(0)
}

fn filter(
    dataset: PathBuf,
    threshold: f64,
    min_still: f64,
    history: usize,
    target: usize,
    json: bool,
) -> Result<i32> {
    use soccerdata::tools::still::{still_mask, StillRule};
    let ds = open_dataset(&dataset)?;
    let rule = StillRule {
        threshold,
        history,
        target,
        min_still: (min_still * 50.0).round() as usize,
    };
    let mut rows = Vec::new();
    let mut masks = Vec::new();
    let mut names = Vec::new();
    let (mut windows, mut still) = (0usize, 0usize);
    for r in ds.recordings() {
        let mask = still_mask(&r.ticks.joint_command, &rule);
        let n = (r.ticks.len() + 1).saturating_sub(target);
        let s = mask.iter().filter(|s| **s).count();
        windows += n;
        still += s;
        rows.push(serde_json::json!({
            "recording": r.meta.name, "windows": n, "still_windows": s,
            "still_minutes": s as f64 / 50.0 / 60.0,
            "still_share": if n > 0 { s as f64 / n as f64 } else { 0.0 },
        }));
        names.push(r.meta.name.clone());
        masks.push(mask);
    }
    drop(ds);
    soccerdata::store::still::save(&dataset, &names, &masks, &rule)
        .with_context(|| format!("storing the mask in {}", dataset.display()))?;
    let share = if windows > 0 {
        still as f64 / windows as f64
    } else {
        0.0
    };
    if json {
        let out = serde_json::json!({
            "rule": rule, "recordings": rows, "windows": windows, "still_windows": still,
            "still_minutes": still as f64 / 50.0 / 60.0, "still_share": share,
        });
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        for r in &rows {
            println!(
                "{}: {} of {} windows still ({:.2} min, {:.1}%)",
                r["recording"].as_str().unwrap_or(""),
                r["still_windows"],
                r["windows"],
                r["still_minutes"].as_f64().unwrap_or(0.0),
                100.0 * r["still_share"].as_f64().unwrap_or(0.0)
            );
        }
        println!(
            "overall: {still} of {windows} windows still ({:.2} min, {:.1}%); mask stored in {}",
            still as f64 / 50.0 / 60.0,
            100.0 * share,
            dataset.display()
        );
    }
    Ok(0)
}
