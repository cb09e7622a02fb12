//! From collected samples to resampled recordings: one per segment of the bag.

use super::extract::{JointSet, Orientation, Sample, Streams};
use super::ImportError;
use crate::joints::{CANONICAL_JOINTS, JOINT_COUNT};
use crate::recording::{Counts, FrameThinning, GameState, ImportReport, Recording, Ticks, TICK_HZ};
use crate::resample::{grid, hold};

/// The samples of one segment, sorted by time (stable, so file order breaks ties).
fn segment_of<T: Copy>(samples: &[Sample<T>], segment: usize) -> Vec<Sample<T>> {
    let mut v: Vec<Sample<T>> = samples
        .iter()
        .filter(|s| s.segment == segment)
        .copied()
        .collect();
    v.sort_by_key(|s| s.t);
    v
}

fn duplicates<T>(sorted: &[Sample<T>]) -> u64 {
    sorted.windows(2).filter(|w| w[0].t == w[1].t).count() as u64
}

/// Per joint: the times at which it was set and the values, from messages naming subsets.
fn per_joint(sorted: &[Sample<JointSet>]) -> Vec<(Vec<i64>, Vec<f64>)> {
    (0..JOINT_COUNT)
        .map(|j| {
            sorted
                .iter()
                .filter(|s| s.value.present & (1 << j) != 0)
                .map(|s| (s.t, s.value.values[j]))
                .unzip()
        })
        .collect()
}

/// Holds each joint's last value at or before every tick; `None` where a joint has none yet.
fn hold_joints(streams: &[(Vec<i64>, Vec<f64>)], ticks: &[i64]) -> Vec<[f64; JOINT_COUNT]> {
    let mut out = vec![[0.0; JOINT_COUNT]; ticks.len()];
    for (j, (times, values)) in streams.iter().enumerate() {
        for (row, idx) in out.iter_mut().zip(hold(times, ticks)) {
            if let Some(i) = idx {
                row[j] = values[i];
            }
        }
    }
    out
}

/// Builds the recordings of every segment; a segment lacking a synchronized modality is
/// reported (as an error in the list) and the others are kept.
pub fn recordings(c: &Streams, name: &str) -> Vec<Result<Recording, ImportError>> {
    let timeline = c.timeline.as_ref().expect("collected");
    let segments = timeline.segments();
    (0..segments)
        .map(|s| build_segment(c, name, s, segments))
        .collect()
}

fn build_segment(
    c: &Streams,
    base: &str,
    segment: usize,
    segments: usize,
) -> Result<Recording, ImportError> {
    let name = if segment == 0 {
        base.to_string()
    } else {
        format!("{base}-seg{segment}")
    };
    let fail = |reason: String| ImportError::NoSync {
        recording: name.clone(),
        reason,
    };
    let s = SegmentSamples::of(c, segment);
    let js_joints = per_joint(&s.js);
    let cmd_joints = per_joint(&s.cmd);
    let (t0, t_last) = synchronized_span(&s, &cmd_joints).map_err(fail)?;
    let tick_ns = grid(t0, t_last, TICK_HZ);
    if tick_ns.is_empty() {
        return Err(fail("the synchronized streams do not overlap".into()));
    }
    let mut warnings = c.warnings.clone();
    warnings.extend(late_joint_warnings(&js_joints, t0));
    let ticks = resample_ticks(&s, &js_joints, &cmd_joints, tick_ns);
    let last_tick = *ticks.time_ns.last().expect("the grid is not empty");
    let (frames, thinned) = kept_frames(&s.images, t0, last_tick);
    let report = ImportReport {
        warnings,
        ..report(
            c,
            &s,
            &ticks,
            (frames.len(), thinned),
            t0,
            segment,
            segments,
        )
    };
    let mut rec = Recording {
        ticks,
        frame_times_ns: frames.iter().map(|&i| s.images[i].t).collect(),
        frame_ordinals: frames.iter().map(|&i| s.images[i].value).collect(),
        ..Recording::default()
    };
    rec.meta.name = name;
    rec.meta.t0_ns = t0;
    rec.meta.topics = c.topics.clone();
    rec.meta.camera_size = c.camera_size;
    rec.meta.report = report;
    Ok(rec)
}

/// One segment's samples of every stream, each sorted by time.
struct SegmentSamples {
    js: Vec<Sample<JointSet>>,
    cmd: Vec<Sample<JointSet>>,
    orient: Vec<Sample<Orientation>>,
    images: Vec<Sample<u64>>,
    game: Vec<Sample<GameState>>,
}

impl SegmentSamples {
    fn of(c: &Streams, segment: usize) -> Self {
        SegmentSamples {
            js: segment_of(&c.joint_states, segment),
            cmd: segment_of(&c.joint_commands, segment),
            orient: segment_of(&c.orientation, segment),
            images: segment_of(&c.images, segment),
            game: segment_of(&c.game_state, segment),
        }
    }
}

/// The origin (when every synchronized stream, and every commanded joint, has started) and
/// the end of the tick grid; the reason when a synchronized modality is missing.
fn synchronized_span(
    s: &SegmentSamples,
    cmd_joints: &[(Vec<i64>, Vec<f64>)],
) -> Result<(i64, i64), String> {
    let first_js = s.js.first().ok_or("no joint state")?.t;
    let mut first_cmd = i64::MIN;
    let mut last_cmd = i64::MAX;
    for (j, (times, _)) in cmd_joints.iter().enumerate() {
        let (Some(first), Some(last)) = (times.first(), times.last()) else {
            return Err(format!("no command for joint {}", CANONICAL_JOINTS[j]));
        };
        first_cmd = first_cmd.max(*first);
        last_cmd = last_cmd.min(*last);
    }
    let first_or = s.orient.first().ok_or("no orientation")?.t;
    let t0 = first_js.max(first_cmd).max(first_or);
    // The grid ends where the first synchronized stream ends: nothing is held past its data.
    let t_last =
        s.js.last()
            .map_or(t0, |x| x.t)
            .min(last_cmd)
            .min(s.orient.last().map_or(t0, |x| x.t));
    Ok((t0, t_last))
}

/// A warning per joint with no state at the origin (held at 0 until its first).
fn late_joint_warnings(js_joints: &[(Vec<i64>, Vec<f64>)], t0: i64) -> Vec<String> {
    js_joints
        .iter()
        .enumerate()
        .filter(|(_, (times, _))| times.first().is_none_or(|&t| t > t0))
        .map(|(j, _)| {
            format!(
                "joint {} has no state at the origin (0 until its first)",
                CANONICAL_JOINTS[j]
            )
        })
        .collect()
}

/// The 50 Hz streams held onto the tick grid.
fn resample_ticks(
    s: &SegmentSamples,
    js_joints: &[(Vec<i64>, Vec<f64>)],
    cmd_joints: &[(Vec<i64>, Vec<f64>)],
    tick_ns: Vec<i64>,
) -> Ticks {
    let or_times: Vec<i64> = s.orient.iter().map(|x| x.t).collect();
    let or_idx = hold(&or_times, &tick_ns);
    let game_times: Vec<i64> = s.game.iter().map(|x| x.t).collect();
    let game_idx = hold(&game_times, &tick_ns);
    let mut ticks = Ticks {
        joint_state: hold_joints(js_joints, &tick_ns),
        joint_command: hold_joints(cmd_joints, &tick_ns),
        ..Ticks::default()
    };
    for (k, _) in tick_ns.iter().enumerate() {
        let o = or_idx[k]
            .map(|i| s.orient[i].value)
            .expect("t0 is after the first orientation");
        ticks.orientation.push(o.q);
        ticks.roll.push(o.roll);
        ticks.pitch.push(o.pitch);
        ticks
            .game_state
            .push(game_idx[k].map_or(GameState::Unknown, |i| s.game[i].value));
    }
    ticks.time_ns = tick_ns;
    ticks
}

/// The camera frames kept, each at its own time: thinned over the whole segment in time
/// order (as the live engine thins from the camera's first frame), then from the newest one
/// at or before the origin (the picture the robot had at tick 0) up to the last tick.
/// Returns their indexes into `images` and how many frames the thinning left out there.
fn kept_frames(images: &[Sample<u64>], t0: i64, last_tick: i64) -> (Vec<usize>, u64) {
    let mut thin = FrameThinning::default();
    let keep: Vec<bool> = images.iter().map(|f| thin.keep(f.t)).collect();
    let end = images.partition_point(|f| f.t <= last_tick);
    let before = images.partition_point(|f| f.t <= t0);
    let start = (0..before).rev().find(|&i| keep[i]).unwrap_or(before);
    let kept: Vec<usize> = (start..end).filter(|&i| keep[i]).collect();
    let thinned = (end - start - kept.len()) as u64;
    (kept, thinned)
}

/// The segment's import report (its warnings left empty, for the caller to fill in).
fn report(
    c: &Streams,
    s: &SegmentSamples,
    ticks: &Ticks,
    (frames, thinned): (usize, u64),
    t0: i64,
    segment: usize,
    segments: usize,
) -> ImportReport {
    let mut anomalies = timeline_anomalies(c);
    anomalies.duplicate_times =
        duplicates(&s.js) + duplicates(&s.cmd) + duplicates(&s.orient) + duplicates(&s.images);
    let n = ticks.len() as u64;
    ImportReport {
        input: Counts {
            joint_states: s.js.len() as u64,
            joint_commands: s.cmd.len() as u64,
            orientation: s.orient.len() as u64,
            images: s.images.len() as u64,
            game_state: s.game.len() as u64,
        },
        stored: Counts {
            joint_states: n,
            joint_commands: n,
            orientation: n,
            images: frames as u64,
            game_state: n,
        },
        frames_thinned: thinned,
        dropped: c.dropped.clone(),
        anomalies,
        imu_source: c.imu_source.clone(),
        duration_s: (ticks.time_ns[ticks.len() - 1] - t0) as f64 / 1e9,
        segment,
        segments,
        warnings: Vec::new(),
    }
}

fn timeline_anomalies(c: &Streams) -> crate::resample::Anomalies {
    c.timeline
        .as_ref()
        .map(|t| t.anomalies.clone())
        .unwrap_or_default()
}
