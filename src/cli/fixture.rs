//! `soccerdata fixture`: a deterministic Bit-Bots-shaped bag, every knob of the generator a
//! flag (defaults: the generator's own).

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use soccerdata::synth::{ChunkCompression, CommandLayout, Fixture, ImageKind, Task, Variation};

fn defaults() -> Fixture {
    Fixture::new("")
}

#[derive(clap::Args)]
pub struct Args {
    /// Where to write the `.mcap`.
    #[arg(short, long)]
    output: PathBuf,
    /// Recorded seconds.
    #[arg(long, default_value_t = defaults().duration)]
    duration: f64,
    #[arg(long, default_value_t = defaults().joint_rate)]
    joint_rate: f64,
    #[arg(long, default_value_t = defaults().imu_rate)]
    imu_rate: f64,
    /// Rate of body-joint commands (the head's have their own rate when partial).
    #[arg(long, default_value_t = defaults().command_rate)]
    command_rate: f64,
    #[arg(long, default_value_t = defaults().head_command_rate)]
    head_command_rate: f64,
    #[arg(long, default_value_t = defaults().tf_rate)]
    tf_rate: f64,
    #[arg(long, default_value_t = defaults().camera_rate)]
    camera_rate: f64,
    /// The camera's frames this many milliseconds after the other streams' samples (its
    /// phase against the tick grid).
    #[arg(long, default_value_t = defaults().camera_offset_ms)]
    camera_offset_ms: f64,
    #[arg(long, default_value_t = defaults().gamestate_rate)]
    gamestate_rate: f64,
    /// raw (bgr8 Image), jpeg (CompressedImage) or none.
    #[arg(long, default_value = "raw")]
    images: ImageKind,
    /// Leave `/imu/data` out (orientation then only in `/tf`).
    #[arg(long)]
    no_imu: bool,
    /// 2024, 2025-01, 2026-04 or head.
    #[arg(long, default_value = "2024")]
    command_layout: CommandLayout,
    /// Command all 20 joints in every message instead of body and head apart.
    #[arg(long)]
    full_commands: bool,
    /// Command topic name (`/joint_command` on newer robots).
    #[arg(long, default_value_t = defaults().command_topic)]
    command_topic: String,
    /// publish_time = stamp + uniform(0, jitter) microseconds.
    #[arg(long, default_value_t = defaults().jitter_us)]
    jitter_us: u64,
    /// Fraction of messages written one place late (out of order in the file).
    #[arg(long, default_value_t = defaults().out_of_order)]
    out_of_order: f64,
    /// At this many seconds the clock jumps backwards by `clock_jump_by`.
    #[arg(long)]
    clock_jump_at: Option<f64>,
    #[arg(long, default_value_t = defaults().clock_jump_by)]
    clock_jump_by: f64,
    /// Cut the finished file to this many bytes (a crashed recorder).
    #[arg(long)]
    truncate: Option<u64>,
    /// none, zstd or lz4.
    #[arg(long, default_value = "none")]
    compression: ChunkCompression,
    /// Write messages outside chunks (no chunk indexes, no compression).
    #[arg(long)]
    no_chunks: bool,
    /// Uncompressed chunk size in bytes (rosbag2's default is 768 KiB).
    #[arg(long, default_value_t = defaults().chunk_size)]
    chunk_size: u64,
    #[arg(long, default_value_t = defaults().seed)]
    seed: u64,
    /// Seconds of each walking phase of the synthetic robot.
    #[arg(long, default_value_t = defaults().walk_s)]
    walk_s: f64,
    /// Seconds of each standing-still phase (commands constant).
    #[arg(long, default_value_t = defaults().stand_s)]
    stand_s: f64,
    /// What the robot does (and the camera shows).
    /// walk, visual-cue or gestures.
    #[arg(long, default_value = "walk")]
    task: Task,
    /// Under `--task gestures`, the probability that a gesture goes up.
    #[arg(long, default_value_t = defaults().gesture_up)]
    gesture_up: f64,
    /// Seeds the task's random draws (cue sides, gesture directions) apart from `--seed`,
    /// which shapes the robot: one robot, other draws.
    #[arg(long, default_value_t = defaults().task_seed)]
    task_seed: u64,
    /// Joint swings per second of walking (the gait's rhythm).
    #[arg(long, default_value_t = defaults().variation.step_hz)]
    step_hz: f64,
    /// Every joint's swing scaled by this.
    #[arg(long, default_value_t = defaults().variation.amplitude)]
    amplitude: f64,
    /// The head's commands sweep this many radians to either side, once every 20 s.
    #[arg(long, default_value_t = defaults().variation.head_drift)]
    head_drift: f64,
    /// Scale of the measured angles' noise, radians: uniform on (-3, 1) times this.
    #[arg(long, default_value_t = defaults().variation.sensor_noise)]
    sensor_noise: f64,
    /// Recording start, seconds since the epoch.
    #[arg(long, default_value_t = defaults().start_sec)]
    start_sec: u64,
}

impl Args {
    fn into_fixture(self) -> Fixture {
        Fixture {
            output: self.output,
            duration: self.duration,
            joint_rate: self.joint_rate,
            imu_rate: self.imu_rate,
            command_rate: self.command_rate,
            head_command_rate: self.head_command_rate,
            tf_rate: self.tf_rate,
            camera_rate: self.camera_rate,
            camera_offset_ms: self.camera_offset_ms,
            gamestate_rate: self.gamestate_rate,
            images: self.images,
            no_imu: self.no_imu,
            command_layout: self.command_layout,
            full_commands: self.full_commands,
            command_topic: self.command_topic,
            jitter_us: self.jitter_us,
            out_of_order: self.out_of_order,
            clock_jump_at: self.clock_jump_at,
            clock_jump_by: self.clock_jump_by,
            truncate: self.truncate,
            compression: self.compression,
            no_chunks: self.no_chunks,
            chunk_size: self.chunk_size,
            seed: self.seed,
            walk_s: self.walk_s,
            stand_s: self.stand_s,
            task: self.task,
            gesture_up: self.gesture_up,
            task_seed: self.task_seed,
            variation: Variation {
                step_hz: self.step_hz,
                amplitude: self.amplitude,
                head_drift: self.head_drift,
                sensor_noise: self.sensor_noise,
            },
            start_sec: self.start_sec,
        }
    }
}

pub fn run(args: Args) -> Result<ExitCode> {
    let fixture = args.into_fixture();
    let report = soccerdata::synth::write_fixture(&fixture)
        .with_context(|| format!("writing {}", fixture.output.display()))?;
    println!("{report}");
    Ok(ExitCode::SUCCESS)
}
