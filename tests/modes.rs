//! Mode shares: one history, two futures (`Task::Gestures`: the arms still for a second,
//! then a gesture up with probability p or down), and a policy that samples each future as
//! often as the data has it, both with its 30-step DDIM and once distilled to one step.
//!
//! Run with `--ignored --nocapture` to see the figures the closing notes quote.

mod common;

use std::path::{Path, PathBuf};

use common::{import_fixtures, scratch};
use soccerdata::joints::JOINT_COUNT;
use soccerdata::model::TrainOptions;
use soccerdata::model::{cpu, Config, Trained};
use soccerdata::synth::{Fixture, ImageKind, Task};
use soccerdata::window::{Window, Windows};

/// Arm joints (shoulders and elbows), where the gestures happen.
const ARMS: std::ops::Range<usize> = soccerdata::synth::ARM_JOINTS;

/// Four 60 s recordings of one robot gesturing up with probability `p`, each with its own
/// draws of the gestures (one held out).
fn gesture_dataset(name: &str, p: f64) -> PathBuf {
    let dir = scratch(name);
    let bags: Vec<Fixture> = (1..=4u64)
        .map(|k| {
            let mut args = Fixture::new(dir.join(format!("gestures{k}.mcap")));
            args.duration = 60.0;
            args.task = Task::Gestures;
            args.gesture_up = p;
            args.task_seed = k;
            args.images = ImageKind::None;
            args.start_sec += k * 1000;
            args
        })
        .collect();
    import_fixtures(&dir, &bags)
}

/// Mean arm offset of a trajectory's last point from the history's last command.
fn arm_offset(last_command: &[f32], trajectory: &[f32]) -> f32 {
    let end = &trajectory[trajectory.len() - JOINT_COUNT..];
    ARMS.map(|j| end[j] - last_command[j]).sum::<f32>() / ARMS.len() as f32
}

/// The window of each gesture's onset: the last one whose history is still (the arms'
/// last quarter second unchanged) while its recorded future moves.
fn onsets(windows: &Windows, recording: usize) -> Vec<Window> {
    let ticks = windows.dataset().recordings()[recording].ticks.len();
    let (history, target) = (windows.spec().history, windows.spec().target);
    let mut found: Vec<Window> = Vec::new();
    let mut previous = false;
    for tick in history..ticks.saturating_sub(target) {
        let w = windows.window(recording, tick).unwrap();
        let last = &w.joint_command_history[(history - 1) * JOINT_COUNT..history * JOINT_COUNT];
        let still = (history - 12..history).all(|s| {
            ARMS.clone()
                .all(|j| (w.joint_command_history[s * JOINT_COUNT + j] - last[j]).abs() < 1e-5)
        });
        let onset = still && arm_offset(last, &w.target).abs() > 0.2;
        if onset {
            if previous {
                found.pop();
            }
            found.push(w);
        }
        previous = onset;
    }
    found
}

/// Shares of samples that went up, went down, and did neither, over all onsets; and the
/// number of onsets whose samples held both gestures.
#[derive(Debug)]
struct Shares {
    up: f64,
    down: f64,
    between: f64,
    onsets: usize,
    onsets_with_both: usize,
}

fn shares(trained: &Trained, onsets: &[Window], per_onset: usize) -> Shares {
    let f = trained.config.model.target;
    let h = trained.config.model.history;
    let (mut up, mut down, mut between, mut both) = (0usize, 0usize, 0usize, 0usize);
    for (i, w) in onsets.iter().enumerate() {
        let last = &w.joint_command_history[(h - 1) * JOINT_COUNT..h * JOINT_COUNT];
        let scale = arm_offset(last, &w.target).abs();
        let samples = trained.samples_of(w, per_onset, None, 77 + i as u64, &cpu());
        let (mut u, mut d) = (0usize, 0usize);
        for s in samples.chunks(f * JOINT_COUNT) {
            let o = arm_offset(last, s);
            if o > scale / 2.0 {
                u += 1;
            } else if o < -scale / 2.0 {
                d += 1;
            } else {
                between += 1;
            }
        }
        both += usize::from(u > 0 && d > 0);
        up += u;
        down += d;
    }
    let n = (onsets.len() * per_onset).max(1) as f64;
    Shares {
        up: up as f64 / n,
        down: down as f64 / n,
        between: between as f64 / n,
        onsets: onsets.len(),
        onsets_with_both: both,
    }
}

/// The gesture onsets of the recordings the teacher did not train on.
fn held_out_onsets(ds: &Path, teacher: &Trained) -> Vec<Window> {
    let split = soccerdata::model::split(ds, &teacher.config, teacher.state.seed).unwrap();
    let mut spec = teacher.config.window_spec();
    spec.stride = 1;
    let windows = Windows::new(split.windows.dataset_arc(), spec).unwrap();
    split
        .validation_set
        .iter()
        .flat_map(|&r| onsets(&windows, r))
        .collect()
}

fn steps(var: &str, default: usize) -> usize {
    std::env::var(var)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn train(ds: &Path, out: &Path) -> Trained {
    let config = match std::env::var("MODES_CONFIG") {
        Ok(j) => Config::from_json(&j).unwrap(),
        Err(_) => Config::tiny(),
    };
    let opts = TrainOptions {
        max_steps: Some(steps("MODES_STEPS", 3000)),
        seed: 1,
        ..Default::default()
    };
    let report = soccerdata::model::train(ds, config, out, &opts).unwrap();
    eprintln!("{report}");
    Trained::load(out, &cpu()).unwrap()
}

fn check(name: &str, p: f64, s: &Shares) {
    eprintln!(
        "{name}, p(up) {p}: up {:.2}, down {:.2}, between {:.2}; both gestures at {} of {} onsets",
        s.up, s.down, s.between, s.onsets_with_both, s.onsets
    );
    assert!(s.onsets >= 20, "{name}: {s:?}");
    assert!((s.up - p).abs() <= 0.10, "{name}: {s:?}");
    assert!(((s.down) - (1.0 - p)).abs() <= 0.10, "{name}: {s:?}");
    assert!(s.between <= 0.10, "{name}: {s:?}");
    assert!(s.onsets_with_both >= 1, "{name}: {s:?}");
}

/// Fails today (issue 20): at p = 0.5 after 3000 steps of `tiny`, x0 prediction with
/// truncated min-SNR samples up 27%, down 27%, between 46%; plain x0 1/64/35; the paper's
/// epsilon 26/20/54. About five minutes a run on two cores; `MODES_STEPS`,
/// `MODES_DISTILL_STEPS` and `MODES_CONFIG` (a config's JSON) set what it trains.
#[test]
#[ignore = "mode shares are off (issue 20); run with --ignored to measure them"]
fn samples_take_each_gesture_as_often_as_the_data_does() {
    for p in [0.5, 0.8] {
        let ds = gesture_dataset(&format!("modes-{p}"), p);
        let teacher_dir = ds.with_file_name("teacher");
        let teacher = train(&ds, &teacher_dir);
        let onsets = held_out_onsets(&ds, &teacher);
        check("teacher DDIM-30", p, &shares(&teacher, &onsets, 16));

        let student_dir = ds.with_file_name("student");
        let opts = soccerdata::model::DistillOptions {
            max_steps: Some(steps("MODES_DISTILL_STEPS", 1000)),
            seed: 3,
            ..Default::default()
        };
        let report = soccerdata::model::distill(&teacher_dir, &ds, &student_dir, &opts).unwrap();
        eprintln!("{report}");
        let student = Trained::load(&student_dir, &cpu()).unwrap();
        check("student", p, &shares(&student, &onsets, 16));
    }
}

/// The sampler's part in the shares, on one teacher: for each `eta:steps` of `MODES_SWEEP`
/// (default `0:30,1:30,0:200,1:200`), the shares of DDIM with that stochasticity and that
/// many steps, at `MODES_P` (default 0.5). `MODES_REUSE=1` samples an already trained
/// teacher again. A measurement, not a check.
#[test]
#[ignore = "a measurement for issue 20; run with --ignored --nocapture"]
fn sampler_sweep() {
    let p: f64 = std::env::var("MODES_P")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(0.5);
    let name = format!("modes-sweep-{p}");
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(&name);
    let teacher_dir = dir.join("teacher");
    let reuse = std::env::var("MODES_REUSE").is_ok() && teacher_dir.join("state.json").is_file();
    let ds = if reuse {
        dir.join("ds")
    } else {
        gesture_dataset(&name, p)
    };
    let mut teacher = if reuse {
        Trained::load(&teacher_dir, &cpu()).unwrap()
    } else {
        train(&ds, &teacher_dir)
    };
    let onsets = held_out_onsets(&ds, &teacher);
    let sweep = std::env::var("MODES_SWEEP").unwrap_or_else(|_| "0:30,1:30,0:200,1:200".into());
    for point in sweep.split(',') {
        let (eta, steps) = point.split_once(':').unwrap();
        teacher.config.model.sample_eta = eta.parse().unwrap();
        teacher.config.model.sample_steps = steps.parse().unwrap();
        let s = shares(&teacher, &onsets, 16);
        eprintln!(
            "eta {eta}, {steps} steps, p(up) {p}: up {:.2}, down {:.2}, between {:.2}; both at {} of {} onsets",
            s.up, s.down, s.between, s.onsets_with_both, s.onsets
        );
    }
}
