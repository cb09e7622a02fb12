//! `soccerdata record`: a ROS 2 bag recorded from a live domain, without ROS.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use soccerdata::ros2::{record, RecordOptions};

#[derive(clap::Args)]
pub struct Args {
    /// The MCAP to write (it appears only when complete).
    #[arg(short, long)]
    output: PathBuf,
    #[arg(long, default_value_t = 0)]
    domain_id: u16,
    /// Only this topic (repeat for more; default every topic on offer, as it appears).
    #[arg(long = "topic")]
    topics: Vec<String>,
    /// Stop after this many seconds (default: until Ctrl-C).
    #[arg(long)]
    duration: Option<f64>,
    /// More directories of .msg files, for types the built-in definitions lack.
    #[arg(long = "msg-path")]
    msg_path: Vec<PathBuf>,
    #[arg(long)]
    json: bool,
}

pub fn run(args: Args) -> Result<ExitCode> {
    let opts = RecordOptions {
        domain_id: args.domain_id,
        topics: args.topics,
        duration: args.duration,
        msg_paths: args.msg_path,
    };
    let bar = indicatif::ProgressBar::new_spinner();
    bar.set_style(
        indicatif::ProgressStyle::with_template("{spinner} recording {pos} messages ({elapsed})")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_spinner()),
    );
    let r = record(&args.output, &opts, super::stop_on_ctrl_c(), |n| {
        bar.set_position(n);
        bar.tick();
    })
    .with_context(|| format!("recording {}", args.output.display()))?;
    bar.finish_and_clear();
    super::report(args.json, &r)
}
