//! `soccerdata drive`: the policy as a live ROS 2 node.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use soccerdata::ros2::{drive, DriveEvent, DriveOptions};

use super::policy::PolicyArgs;

#[derive(clap::Args)]
pub struct Args {
    #[command(flatten)]
    policy: PolicyArgs,
    /// The ROS 2 domain (as ROS_DOMAIN_ID).
    #[arg(long, default_value_t = 0)]
    domain_id: u16,
    /// Commands published per second.
    #[arg(long, default_value_t = 50.0)]
    rate: f64,
    /// A joint state older than this (ms) holds the last command.
    #[arg(long, default_value_t = 100.0)]
    stale_ms: f64,
    /// Publish the commands here (default: the profile's joint-command topic in use).
    #[arg(long)]
    command_topic: Option<String>,
    /// Their message type (default: the type of the robot's own commands).
    #[arg(long)]
    command_type: Option<String>,
    /// Stop after publishing for this many seconds (default: until Ctrl-C).
    #[arg(long)]
    duration: Option<f64>,
    /// Take the time from /clock (`soccerdata play --clock`), as ROS's use_sim_time.
    #[arg(long)]
    use_sim_time: bool,
    /// Write every published command to this MCAP (topic /drive/command).
    #[arg(short, long)]
    output: Option<PathBuf>,
    #[arg(long)]
    json: bool,
}

pub fn run(args: Args) -> Result<ExitCode> {
    let profile = args.policy.profile()?;
    let opts = DriveOptions {
        domain_id: args.domain_id,
        steps: args.policy.steps,
        seed: args.policy.seed,
        rate_hz: args.rate,
        stale_ms: args.stale_ms,
        command_topic: args.command_topic,
        command_type: args.command_type,
        duration: args.duration,
        use_sim_time: args.use_sim_time,
        output: args.output,
        msg_paths: args.policy.msg_path,
    };
    let stop = super::stop_on_ctrl_c();
    let r = drive(
        &args.policy.model,
        &profile,
        &opts,
        stop,
        &mut |e| match e {
            DriveEvent::Waiting(w) => eprintln!("drive: waiting for {}", w.join(", ")),
            DriveEvent::Started { topics } => {
                let t: Vec<String> = topics.iter().map(|(k, v)| format!("{k} {v}")).collect();
                eprintln!(
                    "drive: every input has a sample, running ({})",
                    t.join(", ")
                );
            }
            DriveEvent::Status(s) => eprintln!("drive: {s}"),
        },
    )
    .with_context(|| format!("driving with {}", args.policy.model.display()))?;
    super::report(args.json, &r)
}
