//! Running the inference engine over a recorded bag as if live.
//!
//! The bag is resampled by the import pipeline (causal: a tick holds the last sample at or
//! before it). A simulated clock walks the 50 Hz ticks. At tick `i` the engine holds ticks
//! `< i` and the kept frames at or before tick `i - 1`, each pushed at its own time,
//! exactly a window's history; when it is idle it starts a prediction, whose measured wall
//! time decides when the result reaches the player. Meanwhile the player keeps executing
//! the previous trajectory, and each tick's executed command is compared with the recorded
//! one.

use std::path::{Path, PathBuf};
use std::time::Instant;

use super::execution::ExecutionScore;
use super::infer::{Engine, TickInput};
use super::player::{FakeClock, Player, Trajectory};
use super::timing::EngineTiming;
use crate::bag::values::{floats, header, joint_names};
use crate::bag::{BagWriter, MsgLibrary, Value, WriteError, WriterOptions};
use crate::frame::{resize, FrameEncoding, Rgb, STORED_SIZE};
use crate::import::{frames, BagImport, ImportOptions, ImportProfile};
use crate::joints::JOINT_COUNT;
use crate::model::policy::checkpoint::Trained;
use crate::model::ModelError;

#[derive(Debug, Clone, Default)]
pub struct ReplayOptions {
    /// DDIM steps for a teacher (a student always uses one).
    pub steps: Option<usize>,
    pub seed: u64,
    /// Write the executed commands to this MCAP (`/replay/command`, bitbots JointCommand).
    pub output: Option<PathBuf>,
    /// Stop after this many seconds of the recording.
    pub max_seconds: Option<f64>,
    /// Simulate every inference as taking this long instead of its measured wall time.
    pub latency_ms: Option<f64>,
    /// Directories of .msg files for bags without definitions.
    pub msg_paths: Vec<PathBuf>,
    pub progress: bool,
}

#[derive(Debug, Clone, serde::Serialize)]
pub struct ReplayReport {
    pub recording: String,
    pub ticks: usize,
    #[serde(flatten)]
    pub timing: EngineTiming,
    /// The executed ticks against the recorded commands (point 0 is for the tick the
    /// prediction started at).
    #[serde(flatten)]
    pub score: ExecutionScore,
}

impl std::fmt::Display for ReplayReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{}: {} ticks, {} predictions ({} steps each): latency p50 {:.2} ms, p99 {:.2} ms; executed commands MSE {:.5} rad^2 (hold {:.5}), {} stale ticks, {} points dropped",
            self.recording,
            self.ticks,
            self.timing.inferences,
            self.timing.steps,
            self.timing.latency_ms_p50,
            self.timing.latency_ms_p99,
            self.score.executed_mse,
            self.score.hold_mse,
            self.score.stale_ticks,
            self.score.dropped_points
        )
    }
}

/// Replay `bag` through the model in `model_dir`.
pub fn replay(
    model_dir: &Path,
    bag: &Path,
    profile: &ImportProfile,
    opts: &ReplayOptions,
) -> Result<ReplayReport, ModelError> {
    let trained = Trained::load(model_dir, &crate::model::cpu())?;
    let m = trained.config.model.clone();
    let options = ImportOptions {
        msg_paths: opts.msg_paths.clone(),
        ..ImportOptions::default()
    };
    let import_err = |source| ModelError::Import {
        bag: bag.to_path_buf(),
        source,
    };
    let mut import = BagImport::open(bag, profile, &options).map_err(import_err)?;
    if import.recordings.len() > 1 {
        tracing::warn!(
            "{}: {} segments (clock jumps); replaying the first",
            bag.display(),
            import.recordings.len()
        );
    }
    // Frames of the first segment, at the model's size (pass two of the import).
    let mut pixels: Vec<Rgb> = Vec::new();
    if m.use_images {
        let side = m.image_size;
        frames(&mut import, 0, FrameEncoding::RawRgb, |_, bytes| {
            let full = Rgb {
                width: STORED_SIZE,
                height: STORED_SIZE,
                data: bytes.to_vec(),
            };
            pixels.push(resize(&full, side, side));
            Ok(())
        })
        .map_err(import_err)?;
    }
    let rec = &import.recordings[0];
    let tk = &rec.ticks;
    let mut n = tk.len();
    if let Some(s) = opts.max_seconds {
        n = n.min((s * crate::recording::TICK_HZ) as usize);
    }
    let dt = (1e9 / crate::recording::TICK_HZ) as i64;
    let mut engine = Engine::new(trained, opts.steps, opts.seed);
    let mut player = Player::new(FakeClock::new(tk.time_ns.first().copied().unwrap_or(0)));
    let bar = crate::model::progress(opts.progress, n as u64, "replay", "ticks");
    let mut latencies = Vec::new();
    let mut encodes = Vec::new();
    let mut pending: Option<(i64, Trajectory, usize)> = None;
    let mut current_hold: Option<usize> = None;
    let mut busy_until = i64::MIN;
    let mut pushed_frames = 0usize;
    let mut score = ExecutionScore::new(m.target);
    let mut out_times = Vec::new();
    let mut out_commands = Vec::new();
    for i in 0..n {
        let now = tk.time_ns[i];
        player.clock().set(now);
        if let Some((ready, _, _)) = &pending {
            if *ready <= now {
                let (_, t, hold_tick) = pending.take().expect("checked");
                if player.submit(t) {
                    current_hold = Some(hold_tick);
                }
            }
        }
        if let Some(e) = player.step() {
            let rec_cmd = &tk.joint_command[i];
            let hold = current_hold.map_or(rec_cmd, |h| &tk.joint_command[h]);
            score.add(&e, rec_cmd, hold);
            out_times.push(now);
            out_commands.push(e.command.map(|v| v as f64));
        }
        // Frames the window at tick i may see: those at or before tick i - 1.
        let seen = match i {
            0 => 0,
            _ => rec.frames_until(tk.time_ns[i - 1]),
        };
        while pushed_frames < seen.min(pixels.len()) {
            let began = Instant::now();
            if engine.push_frame(&pixels[pushed_frames], rec.frame_times_ns[pushed_frames]) {
                encodes.push(began.elapsed().as_secs_f64() * 1e3);
            }
            pushed_frames += 1;
        }
        if i > 0 && now >= busy_until {
            let began = Instant::now();
            let flat = engine.infer();
            let ms = opts
                .latency_ms
                .unwrap_or_else(|| began.elapsed().as_secs_f64() * 1e3);
            latencies.push(ms);
            let ready = now + (ms * 1e6) as i64;
            busy_until = ready;
            pending = Some((ready, Trajectory::from_flat(now, dt, &flat), i - 1));
        }
        engine.push_tick(TickInput::from_ticks(tk, i));
        bar.set_position(i as u64 + 1);
    }
    bar.finish_and_clear();
    if let Some(out) = &opts.output {
        write_commands(out, "/replay/command", &out_times, &out_commands)?;
    }
    Ok(ReplayReport {
        recording: rec.meta.name.clone(),
        ticks: n,
        timing: EngineTiming::new(
            engine.steps(),
            &mut latencies,
            &mut encodes,
            engine.frames_encoded(),
        ),
        score: score.finish(player.dropped),
    })
}

/// Executed commands as Bit-Bots `JointCommand`s on `topic`, one per instant, for viewing
/// beside the original bag (`replay -o`, `drive -o`).
pub fn write_commands(
    out: &Path,
    topic: &str,
    times_ns: &[i64],
    commands: &[[f64; JOINT_COUNT]],
) -> Result<(), WriteError> {
    let lib = MsgLibrary::with_paths(&[]);
    let mut w = BagWriter::create(out, &WriterOptions::new("soccerdata-replay"))?;
    let topic = w.add_topic(
        &lib,
        topic,
        "bitbots_msgs/msg/JointCommand",
        &Default::default(),
    )?;
    for (&t, c) in times_ns.iter().zip(commands) {
        let t = t.max(0) as u64;
        let v = Value::Struct(vec![
            ("header", header(t, "")),
            ("joint_names", joint_names(0..JOINT_COUNT)),
            ("positions", floats(*c)),
        ]);
        w.write(topic, t, t, &v)?;
    }
    w.finish()?;
    Ok(())
}
