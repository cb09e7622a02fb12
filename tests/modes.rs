//! Mode shares: one history, two futures (`Task::Gestures`: the arms still for a second,
//! then a gesture up with probability p or down), and a policy that samples each future as
//! often as the data has it, both with its 30-step DDIM and once distilled to one step.
//!
//! Run with `--ignored --nocapture` to see the figures the closing notes quote.

use crate::common;

use std::path::{Path, PathBuf};

use common::{import_fixtures, scratch};
use soccerdata::joints::JOINT_COUNT;
use soccerdata::model::TrainOptions;
use soccerdata::model::{cpu, Config, Trained};
use soccerdata::synth::{Fixture, ImageKind, Task};
use soccerdata::window::{Window, Windows};

/// Arm joints (shoulders and elbows), where the gestures happen.
const ARMS: std::ops::Range<usize> = soccerdata::synth::ARM_JOINTS;

/// `MODES_RECORDINGS` (default eight) 60 s recordings of one robot gesturing up with
/// probability `p`, each with its own draws of the gestures (a quarter held out).
fn gesture_dataset(name: &str, p: f64) -> PathBuf {
    let dir = scratch(name);
    let bags: Vec<Fixture> = (1..=steps("MODES_RECORDINGS", 8) as u64)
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
    /// Each sample's arm offset over its onset's recorded one (1 = the recorded gesture).
    ratios: Vec<f32>,
}

fn shares(trained: &Trained, onsets: &[Window], per_onset: usize) -> Shares {
    let f = trained.config.model.target;
    let h = trained.config.model.history;
    let (mut up, mut down, mut between, mut both) = (0usize, 0usize, 0usize, 0usize);
    let mut ratios = Vec::new();
    for (i, w) in onsets.iter().enumerate() {
        let last = &w.joint_command_history[(h - 1) * JOINT_COUNT..h * JOINT_COUNT];
        let scale = arm_offset(last, &w.target).abs();
        let samples = trained.samples_of(w, per_onset, None, 77 + i as u64, &cpu());
        let (mut u, mut d) = (0usize, 0usize);
        for s in samples.chunks(f * JOINT_COUNT) {
            let o = arm_offset(last, s);
            ratios.push(o / scale);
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
        ratios,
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

/// `tiny` as shipped (`MODES_CONFIG`, a config's JSON, and `MODES_STEPS` to try others).
fn train(ds: &Path, out: &Path) -> Trained {
    let config = match std::env::var("MODES_CONFIG") {
        Ok(j) => Config::from_json(&j).unwrap(),
        Err(_) => Config::tiny(),
    };
    let opts = TrainOptions {
        max_steps: std::env::var("MODES_STEPS")
            .ok()
            .and_then(|v| v.parse().ok()),
        seed: 1,
        ..Default::default()
    };
    let report = soccerdata::model::train(ds, config, out, &opts).unwrap();
    eprintln!("{report}");
    Trained::load(out, &cpu()).unwrap()
}

/// Prints the shares and says what is off, if anything.
fn check(name: &str, p: f64, s: &Shares) -> Option<String> {
    eprintln!(
        "{name}, p(up) {p}: up {:.2}, down {:.2}, between {:.2}; both gestures at {} of {} onsets",
        s.up, s.down, s.between, s.onsets_with_both, s.onsets
    );
    let ok = s.onsets >= 20
        && (s.up - p).abs() <= 0.10
        && (s.down - (1.0 - p)).abs() <= 0.10
        && s.between <= 0.10
        && s.onsets_with_both >= 1;
    (!ok).then(|| {
        format!(
            "{name} at p {p}: up {:.2}, down {:.2}, between {:.2}, both at {} of {} onsets",
            s.up, s.down, s.between, s.onsets_with_both, s.onsets
        )
    })
}

/// Trains a teacher on gestures going up with probability `p`, distills it, and returns
/// what is off in either's shares. The teacher: `tiny` as shipped (8000 steps, EMA 0.999)
/// on six training recordings. The student: `distill`'s defaults (10000 steps, each
/// teacher result used eight times); with 1000 steps its one step blurred the teacher's
/// sharp boundary between the gestures (a fifth of its samples went neither way).
fn teacher_and_student(p: f64) -> Vec<String> {
    let mut failures = Vec::new();
    let ds = gesture_dataset(&format!("modes-{p}"), p);
    let teacher_dir = ds.with_file_name("teacher");
    let teacher = train(&ds, &teacher_dir);
    let onsets = held_out_onsets(&ds, &teacher);
    failures.extend(check("teacher DDIM-30", p, &shares(&teacher, &onsets, 16)));

    let student_dir = ds.with_file_name("student");
    let report =
        soccerdata::model::distill(&teacher_dir, &ds, &student_dir, &distill_options()).unwrap();
    eprintln!("{report}");
    let student = Trained::load(&student_dir, &cpu()).unwrap();
    failures.extend(check("student", p, &shares(&student, &onsets, 16)));
    failures
}

/// `distill`'s defaults (`MODES_DISTILL_STEPS`, `_REUSE` and `_LR` to try others).
fn distill_options() -> soccerdata::model::DistillOptions {
    let var = |k: &str| std::env::var(k).ok();
    let d = soccerdata::model::DistillOptions::default();
    soccerdata::model::DistillOptions {
        max_steps: var("MODES_DISTILL_STEPS").and_then(|v| v.parse().ok()),
        reuse: var("MODES_DISTILL_REUSE").map_or(d.reuse, |v| v.parse().unwrap()),
        lr: var("MODES_DISTILL_LR").and_then(|v| v.parse().ok()),
        seed: 3,
        ..d
    }
}

/// Each test takes about 27 minutes and one core; the two run side by side.
#[test]
#[ignore = "27 minutes on each of two cores; run with --ignored --nocapture"]
fn even_gestures_sample_half_and_half() {
    let failures = teacher_and_student(0.5);
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
#[ignore = "27 minutes on each of two cores; run with --ignored --nocapture"]
fn uneven_gestures_sample_four_to_one() {
    let failures = teacher_and_student(0.8);
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// The sampler's part in the shares, on one teacher: for each `eta:steps` of `MODES_SWEEP`
/// (default `0:30,1:30,0:200,1:200`), the shares of DDIM with that stochasticity and that
/// many steps, at `MODES_P` (default 0.5). `MODES_REUSE=1` samples an already trained
/// teacher again; `MODES_DISTILL=N` also distills it for N steps (as the tests do, with
/// `MODES_DISTILL_REUSE` and `MODES_DISTILL_LR`) and measures the student.
/// A measurement, not a check.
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
    for point in sweep.split(',').filter(|p| !p.is_empty()) {
        let (eta, steps) = point.split_once(':').unwrap();
        teacher.config.model.sample_eta = eta.parse().unwrap();
        teacher.config.model.sample_steps = steps.parse().unwrap();
        let s = shares(&teacher, &onsets, 16);
        eprintln!(
            "eta {eta}, {steps} steps, p(up) {p}: up {:.2}, down {:.2}, between {:.2}; both at {} of {} onsets",
            s.up, s.down, s.between, s.onsets_with_both, s.onsets
        );
        describe(&teacher, &onsets, &s);
    }
    if let Ok(n) = std::env::var("MODES_DISTILL") {
        let student_dir = dir.join(format!("student-{n}"));
        let opts = soccerdata::model::DistillOptions {
            max_steps: Some(n.parse().unwrap()),
            ..distill_options()
        };
        let began = std::time::Instant::now();
        let report = soccerdata::model::distill(&teacher_dir, &ds, &student_dir, &opts).unwrap();
        eprintln!("{report}; {:.0} s", began.elapsed().as_secs_f64());
        let student = Trained::load(&student_dir, &cpu()).unwrap();
        let s = shares(&student, &onsets, 16);
        eprintln!(
            "student of {n} steps, p(up) {p}: up {:.2}, down {:.2}, between {:.2}; both at {} of {} onsets",
            s.up, s.down, s.between, s.onsets_with_both, s.onsets
        );
        describe(&student, &onsets, &s);
    }
}

/// Where the samples land, and the shares after an up and after a down gesture.
fn describe(model: &Trained, onsets: &[Window], s: &Shares) {
    // Where the samples land, in quarters of the recorded gesture (-1 down, +1 up).
    let mut bins = [0usize; 13];
    for r in &s.ratios {
        bins[((r * 4.0).round() + 6.0).clamp(0.0, 12.0) as usize] += 1;
    }
    eprintln!("  offset / recorded, -1.5 .. 1.5 by 0.25: {bins:?}");
    // The shares after an up and after a down gesture: a model that learned a rule
    // from the few gestures it saw differs here (the draws are independent).
    let h = model.config.model.history;
    for (label, after_up) in [("after up", true), ("after down", false)] {
        let some: Vec<Window> = onsets
            .iter()
            .filter(|w| {
                let at =
                    |k: usize| &w.joint_command_history[k * JOINT_COUNT..(k + 1) * JOINT_COUNT];
                (arm_offset(at(h - 1), at(h / 4)) > 0.0) == after_up
            })
            .cloned()
            .collect();
        let s = shares(model, &some, 16);
        eprintln!(
            "  {label}: up {:.2}, down {:.2}, between {:.2} at {} onsets",
            s.up, s.down, s.between, s.onsets
        );
    }
}
