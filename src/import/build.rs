//! From collected samples to resampled recordings: one per segment of the bag.

use super::extract::{Collected, JointSet, Sample};
use super::ImportError;
use crate::joints::{CANONICAL_JOINTS, JOINTS};
use crate::recording::{
    Counts, GameState, ImageTicks, ImportReport, Recording, Ticks, IMAGE_HZ, TICK_HZ,
};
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
    (0..JOINTS)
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
fn hold_joints(streams: &[(Vec<i64>, Vec<f64>)], ticks: &[i64]) -> Vec<[f64; JOINTS]> {
    let mut out = vec![[0.0; JOINTS]; ticks.len()];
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
pub fn build(c: &Collected, name: &str) -> Vec<Result<Recording, ImportError>> {
    let timeline = c.timeline.as_ref().expect("collected");
    let segments = timeline.segments();
    (0..segments)
        .map(|s| build_segment(c, name, s, segments))
        .collect()
}

fn build_segment(
    c: &Collected,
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
    let js = segment_of(&c.joint_states, segment);
    let cmd = segment_of(&c.joint_commands, segment);
    let orient = segment_of(&c.orientation, segment);
    let images = segment_of(&c.images, segment);
    let game = segment_of(&c.game_state, segment);

    let js_joints = per_joint(&js);
    let cmd_joints = per_joint(&cmd);
    let first_js = js.first().ok_or_else(|| fail("no joint state".into()))?.t;
    let mut first_cmd = i64::MIN;
    let mut last_cmd = i64::MAX;
    for (j, (times, _)) in cmd_joints.iter().enumerate() {
        let (Some(first), Some(last)) = (times.first(), times.last()) else {
            return Err(fail(format!(
                "no command for joint {}",
                CANONICAL_JOINTS[j]
            )));
        };
        first_cmd = first_cmd.max(*first);
        last_cmd = last_cmd.min(*last);
    }
    let first_or = orient
        .first()
        .ok_or_else(|| fail("no orientation".into()))?
        .t;
    let t0 = first_js.max(first_cmd).max(first_or);
    // The grid ends where the first synchronized stream ends: nothing is held past its data.
    let t_last = js
        .last()
        .map_or(t0, |s| s.t)
        .min(last_cmd)
        .min(orient.last().map_or(t0, |s| s.t));
    let tick_ns = grid(t0, t_last, TICK_HZ);
    if tick_ns.is_empty() {
        return Err(fail("the synchronized streams do not overlap".into()));
    }
    let mut warnings = c.warnings.clone();
    for (j, (times, _)) in js_joints.iter().enumerate() {
        if times.first().is_none_or(|&t| t > t0) {
            warnings.push(format!(
                "joint {} has no state at the origin (0 until its first)",
                CANONICAL_JOINTS[j]
            ));
        }
    }

    let or_times: Vec<i64> = orient.iter().map(|s| s.t).collect();
    let or_idx = hold(&or_times, &tick_ns);
    let game_times: Vec<i64> = game.iter().map(|s| s.t).collect();
    let game_idx = hold(&game_times, &tick_ns);
    let mut ticks = Ticks {
        joint_state: hold_joints(&js_joints, &tick_ns),
        joint_command: hold_joints(&cmd_joints, &tick_ns),
        ..Ticks::default()
    };
    for (k, _) in tick_ns.iter().enumerate() {
        let o = or_idx[k]
            .map(|i| orient[i].value)
            .expect("t0 is after the first orientation");
        ticks.orientation.push(o.q);
        ticks.roll.push(o.roll);
        ticks.pitch.push(o.pitch);
        ticks
            .game_state
            .push(game_idx[k].map_or(GameState::Unknown, |i| game[i].value));
    }
    ticks.time_ns = tick_ns;

    // Images: every fifth tick; each holds the last frame at or before it, stored once.
    let image_ns = grid(t0, t_last, IMAGE_HZ);
    let frame_times: Vec<i64> = images.iter().map(|s| s.t).collect();
    let frame_idx = hold(&frame_times, &image_ns);
    let mut image_ticks = ImageTicks::default();
    let mut frames: Vec<usize> = Vec::new();
    for (tick, idx) in image_ns.iter().zip(frame_idx) {
        image_ticks.time_ns.push(*tick);
        match idx {
            Some(i) => {
                if frames.last() != Some(&i) {
                    frames.push(i);
                }
                image_ticks.frame.push(Some((frames.len() - 1) as u32));
                image_ticks.source_time_ns.push(Some(images[i].t));
            }
            None => {
                image_ticks.frame.push(None);
                image_ticks.source_time_ns.push(None);
            }
        }
    }
    let mut anomalies = timeline_anomalies(c);
    anomalies.duplicate_times =
        duplicates(&js) + duplicates(&cmd) + duplicates(&orient) + duplicates(&images);
    let n = ticks.len() as u64;
    let report = ImportReport {
        input: Counts {
            joint_states: js.len() as u64,
            joint_commands: cmd.len() as u64,
            orientation: orient.len() as u64,
            images: images.len() as u64,
            game_state: game.len() as u64,
        },
        stored: Counts {
            joint_states: n,
            joint_commands: n,
            orientation: n,
            images: frames.len() as u64,
            game_state: n,
        },
        dropped: c.dropped.clone(),
        anomalies,
        imu_source: c.imu_source.clone(),
        duration_s: (ticks.time_ns[ticks.len() - 1] - t0) as f64 / 1e9,
        segment,
        segments,
        warnings,
    };
    let mut rec = Recording {
        ticks,
        images: image_ticks,
        frame_times_ns: frames.iter().map(|&i| images[i].t).collect(),
        frame_ordinals: frames.iter().map(|&i| images[i].value).collect(),
        ..Recording::default()
    };
    rec.meta.name = name;
    rec.meta.t0_ns = t0;
    rec.meta.topics = c.topics.clone();
    rec.meta.camera_size = c.camera_size;
    rec.meta.report = report;
    Ok(rec)
}

fn timeline_anomalies(c: &Collected) -> crate::resample::Anomalies {
    c.timeline
        .as_ref()
        .map(|t| t.anomalies.clone())
        .unwrap_or_default()
}
