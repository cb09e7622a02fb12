//! Import: causality against a brute-force reference, writer independence, command layouts,
//! IMU from tf, and both stores.

use crate::common;

use std::path::{Path, PathBuf};

use common::{scratch, shared};
use soccerdata::bag::{Bag, BagError, Filter, Flow, Value};
use soccerdata::import::{BagImport, ImportOptions, ImportProfile};
use soccerdata::joints::{CANONICAL_JOINTS, JOINT_COUNT};
use soccerdata::recording::Recording;
use soccerdata::synth::{self, Fixture, ImageKind};

fn bitbots() -> ImportProfile {
    ImportProfile::load("bit-bots").unwrap()
}

fn no_images() -> ImportOptions {
    ImportOptions {
        images: false,
        ..ImportOptions::default()
    }
}

fn floats(v: &Value<'_>) -> Vec<f64> {
    match v {
        Value::Array(a) => a
            .iter()
            .map(|x| {
                if let Value::Float(f) = x {
                    *f
                } else {
                    f64::NAN
                }
            })
            .collect(),
        _ => Vec::new(),
    }
}

fn strings(v: &Value<'_>) -> Vec<String> {
    match v {
        Value::Array(a) => a
            .iter()
            .map(|x| {
                if let Value::String(s) = x {
                    s.to_string()
                } else {
                    String::new()
                }
            })
            .collect(),
        _ => Vec::new(),
    }
}

/// The samples of a bag as (time, joint, value), decoded with the value tree (not the
/// projections import uses), in file order.
struct Reference {
    states: Vec<(i64, usize, f64)>,
    commands: Vec<(i64, usize, f64)>,
    /// (time, roll, pitch) by an independent rotation-matrix formula.
    orientation: Vec<(i64, f64, f64)>,
}

fn roll_pitch_by_matrix(x: f64, y: f64, z: f64, w: f64) -> (f64, f64) {
    let n = (x * x + y * y + z * z + w * w).sqrt();
    let (x, y, z, w) = (x / n, y / n, z / n, w / n);
    let r31 = 2.0 * (x * z - w * y);
    let r32 = 2.0 * (y * z + w * x);
    let r33 = 1.0 - 2.0 * (x * x + y * y);
    (r32.atan2(r33), -r31.asin())
}

fn reference(path: &Path, tf: bool) -> Reference {
    let bag = Bag::open(path).unwrap();
    let mut r = Reference {
        states: Vec::new(),
        commands: Vec::new(),
        orientation: Vec::new(),
    };
    let index = |name: &str| CANONICAL_JOINTS.iter().position(|c| *c == name).unwrap();
    bag.read(&Filter::default(), |m| {
        let v = m.decode()?;
        let t = m.publish_time as i64;
        match m.topic.name.as_str() {
            "/joint_states" => {
                for (n, p) in strings(v.get("name").unwrap())
                    .iter()
                    .zip(floats(v.get("position").unwrap()))
                {
                    r.states.push((t, index(n), p));
                }
            }
            "/DynamixelController/command" => {
                for (n, p) in strings(v.get("joint_names").unwrap())
                    .iter()
                    .zip(floats(v.get("positions").unwrap()))
                {
                    r.commands.push((t, index(n), p));
                }
            }
            "/imu/data" if !tf => {
                let q = v.get("orientation").unwrap();
                let f = |k: &str| {
                    if let Some(Value::Float(x)) = q.get(k) {
                        *x
                    } else {
                        f64::NAN
                    }
                };
                let (roll, pitch) = roll_pitch_by_matrix(f("x"), f("y"), f("z"), f("w"));
                r.orientation.push((t, roll, pitch));
            }
            "/tf" if tf => {
                let Some(Value::Array(ts)) = v.get("transforms") else {
                    panic!()
                };
                for tr in ts {
                    let frame = tr.get("header").and_then(|h| h.get("frame_id"));
                    let child = tr.get("child_frame_id");
                    if frame == Some(&Value::String("base_link".into()))
                        && child == Some(&Value::String("base_footprint".into()))
                    {
                        let q = tr.get("transform").and_then(|t| t.get("rotation")).unwrap();
                        let f = |k: &str| {
                            if let Some(Value::Float(x)) = q.get(k) {
                                *x
                            } else {
                                f64::NAN
                            }
                        };
                        // The torso is the inverse of base_link -> base_footprint.
                        let (roll, pitch) = roll_pitch_by_matrix(-f("x"), -f("y"), -f("z"), f("w"));
                        r.orientation.push((t, roll, pitch));
                    }
                }
            }
            _ => {}
        }
        Ok::<_, BagError>(Flow::Continue)
    })
    .unwrap();
    r
}

/// The last value at or before `tick` by brute force (ties: the later in file order).
fn last_at(samples: &[(i64, usize, f64)], joint: usize, tick: i64) -> Option<f64> {
    let mut best: Option<(i64, f64)> = None;
    for &(t, j, v) in samples {
        if j == joint && t <= tick && best.is_none_or(|(bt, _)| t >= bt) {
            best = Some((t, v));
        }
    }
    best.map(|b| b.1)
}

fn check_causal(path: &Path, rec: &Recording, tf: bool) {
    let r = reference(path, tf);
    let first = |s: &[(i64, usize, f64)], j: usize| {
        s.iter().filter(|x| x.1 == j).map(|x| x.0).min().unwrap()
    };
    let t0 = (0..JOINT_COUNT)
        .map(|j| first(&r.commands, j))
        .max()
        .unwrap()
        .max(r.states.iter().map(|x| x.0).min().unwrap())
        .max(r.orientation.iter().map(|x| x.0).min().unwrap());
    assert_eq!(rec.meta.t0_ns, t0, "origin");
    let ticks = &rec.ticks;
    for (k, &tick) in ticks.time_ns.iter().enumerate() {
        assert_eq!(tick, t0 + (k as f64 * 1e9 / 50.0).round() as i64);
        for j in 0..JOINT_COUNT {
            assert_eq!(
                Some(ticks.joint_state[k][j]),
                last_at(&r.states, j, tick).or(Some(0.0)),
                "state {j} tick {k}"
            );
            assert_eq!(
                Some(ticks.joint_command[k][j]),
                last_at(&r.commands, j, tick),
                "command {j} tick {k}"
            );
        }
        let (_, roll, pitch) = *r
            .orientation
            .iter()
            .filter(|o| o.0 <= tick)
            .max_by_key(|o| o.0)
            .unwrap();
        assert!(
            (ticks.roll[k] - roll).abs() < 1e-9 && (ticks.pitch[k] - pitch).abs() < 1e-9,
            "orientation tick {k}"
        );
    }
}

fn generate(dir: &Path, name: &str, edit: impl FnOnce(&mut Fixture)) -> PathBuf {
    let mut a = Fixture::new(dir.join(name));
    a.duration = 3.0;
    a.images = ImageKind::None;
    edit(&mut a);
    synth::write_fixture(&a).unwrap();
    a.output
}

#[test]
fn every_stored_value_is_the_last_sample_at_or_before_its_tick() {
    let dir = scratch("import_causal");
    for (name, jitter, ooo) in [
        ("plain.mcap", 0, 0.0),
        ("jitter.mcap", 9000, 0.0),
        ("reordered.mcap", 5000, 0.3),
    ] {
        let path = generate(&dir, name, |a| {
            a.jitter_us = jitter;
            a.out_of_order = ooo;
        });
        let import = BagImport::open(&path, &bitbots(), &no_images()).unwrap();
        assert_eq!(import.recordings.len(), 1);
        check_causal(&path, &import.recordings[0], false);
    }
}

#[test]
fn tf_only_orientation_matches_an_independent_reconstruction() {
    let dir = scratch("import_tf");
    let path = generate(&dir, "tf.mcap", |a| a.no_imu = true);
    let import = BagImport::open(&path, &bitbots(), &no_images()).unwrap();
    let rec = &import.recordings[0];
    assert!(
        rec.meta.report.imu_source.starts_with("tf"),
        "{}",
        rec.meta.report.imu_source
    );
    check_causal(&path, rec, true);
    // And against the synthetic robot's own torso angles at the tf stamps.
    let motion = synth::Motion::new(1);
    let (roll, pitch) = motion.roll_pitch(1.0);
    let k = rec
        .ticks
        .time_ns
        .iter()
        .position(|&t| t >= rec.meta.t0_ns + 1_100_000_000)
        .unwrap();
    assert!((rec.ticks.roll[k] - roll).abs() < 0.05 && (rec.ticks.pitch[k] - pitch).abs() < 0.05);
}

/// Rewrites a bag, adding `delta` to every joint position of messages published after `after`.
fn perturb_after(src: &Path, dst: &Path, after: u64, delta: f64) {
    common::rewrite_after(src, dst, after, |topic, data| {
        if !(topic.name == "/joint_states" || topic.name.ends_with("command")) {
            return None;
        }
        let plan = topic.decoder.as_ref().unwrap();
        let v = plan.decode(data).unwrap();
        let Value::Struct(fields) = v else { panic!() };
        let fields = fields
            .into_iter()
            .map(|(k, v)| match (k, v) {
                ("position" | "positions", Value::Array(a)) => (
                    k,
                    Value::Array(
                        a.into_iter()
                            .map(|x| {
                                if let Value::Float(f) = x {
                                    Value::Float(f + delta)
                                } else {
                                    x
                                }
                            })
                            .collect(),
                    ),
                ),
                (k, v) => (k, v),
            })
            .collect();
        Some(plan.encode(&Value::Struct(fields)).unwrap())
    });
}

#[test]
fn changing_a_sample_after_a_tick_never_changes_that_tick() {
    let dir = scratch("import_future");
    let path = generate(&dir, "base.mcap", |a| a.jitter_us = 5000);
    let base = BagImport::open(&path, &bitbots(), &no_images())
        .unwrap()
        .recordings
        .remove(0);
    for cut_s in [0.5, 1.37, 2.2] {
        let after = base.meta.t0_ns as u64 + (cut_s * 1e9) as u64;
        let changed_path = dir.join(format!("changed-{cut_s}.mcap"));
        perturb_after(&path, &changed_path, after, 0.25);
        let changed = BagImport::open(&changed_path, &bitbots(), &no_images())
            .unwrap()
            .recordings
            .remove(0);
        assert_eq!(base.ticks.time_ns, changed.ticks.time_ns);
        let mut differs_later = false;
        for k in 0..base.ticks.len() {
            let same = base.ticks.joint_state[k] == changed.ticks.joint_state[k]
                && base.ticks.joint_command[k] == changed.ticks.joint_command[k];
            if (base.ticks.time_ns[k] as u64) <= after {
                assert!(
                    same,
                    "tick {k} at or before the change moved (cut {cut_s} s)"
                );
            } else if !same {
                differs_later = true;
            }
        }
        assert!(
            differs_later,
            "the change after {cut_s} s shows nowhere: the test could not fail"
        );
    }
}

fn header_stamp_profile() -> ImportProfile {
    let text = include_str!("../importers/bit-bots.toml").replace(
        "time_source = \"publish_time\"",
        "time_source = \"header.stamp\"",
    );
    ImportProfile::parse("bit-bots/header.stamp", &text).unwrap()
}

/// A recording with its frames, for whole-dataset comparisons.
fn import_with_frames(path: &Path, profile: &ImportProfile) -> Vec<(Recording, Vec<Vec<u8>>)> {
    let mut import = BagImport::open(path, profile, &ImportOptions::default()).unwrap();
    let mut out = Vec::new();
    for r in 0..import.recordings.len() {
        let mut frames = Vec::new();
        soccerdata::import::frames(
            &mut import,
            r,
            soccerdata::frame::FrameEncoding::Jpeg(90),
            |_, b| {
                frames.push(b.to_vec());
                Ok(())
            },
        )
        .unwrap();
        out.push(frames);
    }
    import.recordings.into_iter().zip(out).collect()
}

#[test]
fn both_writers_give_identical_datasets() {
    // The rosbags writer sets publish_time = log_time, so compare on header stamps: the one
    // clock both files carry identically (their CDR payloads are byte-identical).
    let p = header_stamp_profile();
    let a = import_with_frames(&shared("robot/mcap_ros2_tiny_0.5s.mcap"), &p);
    let b = import_with_frames(&shared("robot/rosbags_tiny_0.5s"), &p);
    assert_eq!(a.len(), 1);
    assert_eq!(a.len(), b.len());
    let ((ra, fa), (rb, fb)) = (&a[0], &b[0]);
    assert!(!ra.ticks.is_empty());
    assert_eq!(ra.ticks, rb.ticks);
    assert_eq!(ra.frame_times_ns, rb.frame_times_ns);
    assert_eq!(fa, fb);
    assert!(!fa.is_empty());
}

#[test]
fn four_command_layouts_give_the_same_joint_commands() {
    let runs: Vec<Recording> = ["", "_jc2025", "_jc2026-04", "_jchead"]
        .iter()
        .map(|s| {
            BagImport::open(
                &shared(&format!("robot/mcap_ros2_tiny_0.5s{s}.mcap")),
                &bitbots(),
                &no_images(),
            )
            .unwrap()
            .recordings
            .remove(0)
        })
        .collect();
    for r in &runs[1..] {
        assert_eq!(r.ticks.joint_command, runs[0].ticks.joint_command);
        assert_eq!(r.ticks.time_ns, runs[0].ticks.time_ns);
    }
    assert!(runs[0].ticks.len() > 10);
}

#[test]
fn robot_fixture_is_causal_too() {
    let path = shared("robot/mcap_ros2_tiny_0.5s.mcap");
    let import = BagImport::open(&path, &bitbots(), &no_images()).unwrap();
    check_causal(&path, &import.recordings[0], false);
    // Its tf carries the inverse of its IMU: both sources agree on roll and pitch.
    let tf_profile = ImportProfile::parse(
        "tf",
        &include_str!("../importers/bit-bots.toml").replace("source = \"auto\"", "source = \"tf\""),
    )
    .unwrap();
    let tf = BagImport::open(&path, &tf_profile, &no_images()).unwrap();
    check_causal(&path, &tf.recordings[0], true);
}

#[test]
fn a_backwards_clock_jump_splits_the_recording() {
    let dir = scratch("import_jump");
    let path = generate(&dir, "jump.mcap", |a| {
        a.duration = 6.0;
        a.clock_jump_at = Some(3.0);
        a.clock_jump_by = 10.0;
    });
    let import = BagImport::open(&path, &bitbots(), &no_images()).unwrap();
    assert_eq!(import.recordings.len(), 2, "{:?}", import.failed_segments);
    assert_eq!(import.recordings[1].meta.name, "jump-seg1");
    for r in &import.recordings {
        assert_eq!(r.meta.report.anomalies.clock_jumps, 1);
        assert!(
            r.meta.report.duration_s > 2.5 && r.meta.report.duration_s < 3.1,
            "{}",
            r.meta.report.duration_s
        );
        assert!(r.ticks.time_ns.windows(2).all(|w| w[1] > w[0]));
    }
}

#[test]
fn a_bag_without_a_required_topic_fails_naming_it() {
    let err = BagImport::open(
        &shared("rosbag2/rosbag2_py/test/resources/mcap/talker/talker.mcap"),
        &bitbots(),
        &no_images(),
    )
    .err()
    .unwrap()
    .to_string();
    assert!(
        err.contains("joint states") && err.contains("/joint_states"),
        "{err}"
    );
}

/// The camera's frame times as the profile orders them (publish time), ascending.
fn camera_times(bag: &Path) -> Vec<i64> {
    let bag = Bag::open(bag).unwrap();
    let mut times = Vec::new();
    bag.read(&Filter::topics(["/camera/image_proc"]), |m| {
        times.push(m.publish_time as i64);
        Ok::<_, BagError>(Flow::Continue)
    })
    .unwrap();
    times.sort();
    times
}

#[test]
fn every_camera_frame_is_kept_at_its_own_time_and_a_fast_camera_thinned_evenly() {
    use soccerdata::store::Dataset;
    use soccerdata::window::{WindowSpec, Windows};
    let root = scratch("import_frames");
    // The camera's phase on the grid (0 ms), just off it (1 ms: the frames' 0-5 ms publish
    // jitter carries them across image-tick boundaries) and away from it (50 ms).
    for (rate, offset_ms) in [
        (10.0, 0.0),
        (10.0, 1.0),
        (10.0, 50.0),
        (30.0, 0.0),
        (30.0, 17.0),
    ] {
        let dir = root.join(format!("{rate}-{offset_ms}"));
        std::fs::create_dir_all(&dir).unwrap();
        let mut bag = Fixture::new(dir.join("cam.mcap"));
        bag.duration = 6.0;
        bag.camera_rate = rate;
        bag.camera_offset_ms = offset_ms;
        let ds = std::sync::Arc::new(
            Dataset::open(common::import_fixtures(&dir, std::slice::from_ref(&bag))).unwrap(),
        );
        let rec = &ds.recordings()[0];
        let case = format!("{rate} Hz camera, {offset_ms} ms off the grid");
        let (t0, last_tick) = (rec.ticks.time_ns[0], *rec.ticks.time_ns.last().unwrap());
        let all = camera_times(&bag.output);
        // 10 Hz: every frame; 30 Hz: every third of the camera's frames; from the newest at
        // or before the origin up to the last tick.
        let every = if rate == 10.0 { 1 } else { 3 };
        let from = |times: &[i64]| {
            let start = times.iter().rposition(|&t| t <= t0).unwrap_or(0);
            times[start..]
                .iter()
                .copied()
                .filter(|&t| t <= last_tick)
                .collect::<Vec<i64>>()
        };
        let want = from(&all.iter().copied().step_by(every).collect::<Vec<_>>());
        assert_eq!(rec.frame_times_ns, want, "{case}");
        let report = &rec.meta.report;
        assert_eq!(report.input.images, all.len() as u64, "{case}");
        assert_eq!(report.stored.images, want.len() as u64, "{case}");
        let offered = all
            .iter()
            .filter(|&&t| t >= want[0] && t <= last_tick)
            .count();
        assert_eq!(
            report.frames_thinned,
            (offered - want.len()) as u64,
            "{case}"
        );
        // Stats see the camera cover the recording.
        let cover = &soccerdata::tools::stats(&ds).recordings[0].frames;
        assert!((cover.per_second - 10.0).abs() < 0.3, "{case}: {cover:?}");
        assert!(
            cover.fresh_share > 0.97 && cover.longest_gap_s < 0.11,
            "{case}: {cover:?}"
        );
        // In every window the frames are distinct, in time order, at or before its newest
        // history tick; over all windows every kept frame up to the last one's is shown.
        let spec = WindowSpec {
            images: false,
            ..WindowSpec::default()
        };
        let windows = Windows::new(ds.clone(), spec.clone()).unwrap();
        let mut shown = std::collections::BTreeSet::new();
        let last = rec.ticks.len() - spec.target;
        for i in 1..=last {
            let w = windows.window(0, i).unwrap();
            let times: Vec<i64> = w.image_times_ns.iter().flatten().copied().collect();
            assert!(
                times.windows(2).all(|p| p[0] < p[1]),
                "{case}, tick {i}: {times:?}"
            );
            assert!(
                times.iter().all(|&t| t <= rec.ticks.time_ns[i - 1]),
                "{case}, tick {i}"
            );
            shown.extend(times);
        }
        let visible: Vec<i64> = want
            .iter()
            .copied()
            .filter(|&t| t <= rec.ticks.time_ns[last - 1])
            .collect();
        assert_eq!(shown.into_iter().collect::<Vec<_>>(), visible, "{case}");
    }
}

/// The stored frames are the recorded `bgr8` frames with their channels put in RGB order,
/// resized, in frame order: SQLite's raw RGB exactly, Parquet's JPEG within its loss and far
/// from the frames with red and blue left swapped. (Import resizes `bgr8` frames as they
/// come and swaps after; here the swap comes first, by hand, from the generator's pixels.)
#[test]
fn stored_frames_are_the_recorded_ones_in_rgb_order() {
    use soccerdata::frame::{resize, FrameEncoding, Rgb};
    let dir = scratch("import_frame_order");
    let path = generate(&dir, "raw.mcap", |f| f.images = ImageKind::Raw);
    let mut import = BagImport::open(&path, &bitbots(), &ImportOptions::default()).unwrap();
    let ordinals = import.recordings[0].frame_ordinals.clone();
    assert!(ordinals.len() >= 20, "{} frames", ordinals.len());
    let want = |ordinal: u64, swap: bool| {
        let mut bgr = Vec::new();
        synth::paint_frame(ordinal, &mut bgr);
        let data = bgr
            .chunks_exact(3)
            .flat_map(|p| {
                if swap {
                    [p[2], p[1], p[0]]
                } else {
                    [p[0], p[1], p[2]]
                }
            })
            .collect();
        let raw = Rgb {
            width: 512,
            height: 384,
            data,
        };
        resize(&raw, 480, 480).data
    };
    let mean_error = |a: &[u8], b: &[u8]| {
        a.iter()
            .zip(b)
            .map(|(&x, &y)| (x as f64 - y as f64).abs())
            .sum::<f64>()
            / a.len() as f64
    };
    for encoding in [FrameEncoding::RawRgb, FrameEncoding::Jpeg(90)] {
        let mut stored = Vec::new();
        soccerdata::import::frames(&mut import, 0, encoding, |f, bytes| {
            stored.push((f, bytes.to_vec()));
            Ok(())
        })
        .unwrap();
        let indices: Vec<u32> = stored.iter().map(|(f, _)| *f).collect();
        assert_eq!(indices, (0..ordinals.len() as u32).collect::<Vec<_>>());
        for (f, bytes) in &stored {
            let ordinal = ordinals[*f as usize];
            match encoding {
                FrameEncoding::RawRgb => assert!(*bytes == want(ordinal, true), "frame {f}"),
                FrameEncoding::Jpeg(_) => {
                    let got = image::load_from_memory(bytes).unwrap().to_rgb8().into_raw();
                    let right = mean_error(&got, &want(ordinal, true));
                    let swapped = mean_error(&got, &want(ordinal, false));
                    assert!(
                        right < 10.0 && right * 3.0 < swapped,
                        "frame {f}: {right:.2} from the frame, {swapped:.2} from it swapped"
                    );
                }
            }
        }
    }
}

/// Frames converted beside pass one (`early::convert`, told the first frames' ordinals)
/// are handed on first by pass two, which converts only those after them; frames told
/// that are not the recording's first ones are left out, and pass two converts every frame.
#[test]
fn frames_converted_early_go_first_and_pass_two_does_the_rest() {
    use soccerdata::frame::FrameEncoding;
    use soccerdata::import::{early, frames};
    let dir = scratch("import_early_frames");
    let path = generate(&dir, "raw.mcap", |f| f.images = ImageKind::Raw);
    let stored = |early_ordinals: &[u64]| {
        let mut import = BagImport::open(&path, &bitbots(), &ImportOptions::default()).unwrap();
        let (tell, kept) = std::sync::mpsc::channel();
        early_ordinals.iter().for_each(|&o| tell.send(o).unwrap());
        drop(tell);
        // Converted early as raw RGB, the rest as JPEG: which is which shows who made it.
        let raw = FrameEncoding::RawRgb;
        let go_on = std::sync::atomic::AtomicBool::new(false);
        let options = ImportOptions::default();
        let early = early::convert(&path, &bitbots(), &options, raw, kept, &go_on);
        assert_eq!(early.len(), early_ordinals.len());
        import.converted_early(early);
        let mut out = Vec::new();
        frames(&mut import, 0, FrameEncoding::Jpeg(90), |f, bytes| {
            out.push((f, bytes.to_vec()));
            Ok(())
        })
        .unwrap();
        (import.recordings[0].frame_ordinals.clone(), out)
    };
    let (ordinals, all_jpeg) = stored(&[]);
    assert!(ordinals.len() >= 20, "{} frames", ordinals.len());
    let raw_size = 480 * 480 * 3;
    assert!(all_jpeg.iter().all(|(_, b)| b.len() < raw_size));
    let (_, mixed) = stored(&ordinals[..7]);
    assert_eq!(mixed.len(), ordinals.len());
    for (k, ((f, bytes), (g, jpeg))) in mixed.iter().zip(&all_jpeg).enumerate() {
        assert_eq!((*f, *g), (k as u32, k as u32));
        if k < 7 {
            assert_eq!(bytes.len(), raw_size, "frame {k} converted early");
        } else {
            assert_eq!(bytes, jpeg, "frame {k} converted by pass two");
        }
    }
    // Told from the second frame on: not the recording's first frames, none used.
    let (_, skipped) = stored(&ordinals[1..5]);
    assert_eq!(skipped, all_jpeg);
}
