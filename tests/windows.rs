//! Windows: equal to a brute-force reference, the same from either backend, exported and
//! re-imported unchanged, and readable from SoccerDiffusion's own SQLite.

use crate::common;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Arc;

use common::{scratch, shared};
use soccerdata::joints::JOINT_COUNT;
use soccerdata::recording::Recording;
use soccerdata::store::Dataset;
use soccerdata::window::{OrientationRep, Padding, WindowSpec, Windows};

fn sample() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/sample.mcap")
}

fn import(bag: &Path, out: &Path, format: &str) {
    let o = Command::new(env!("CARGO_BIN_EXE_soccerdata"))
        .args(["import", "--profile", "bit-bots", "--format", format, "-o"])
        .arg(out)
        .arg(bag)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

/// States, command history, target, pad mask and frames of a window.
type Expected = (Vec<f32>, Vec<f32>, Vec<f32>, Vec<bool>, Vec<Option<u32>>);

/// The window at tick `i` computed naively from the stored ticks.
fn reference(rec: &Recording, i: usize, spec: &WindowSpec) -> Expected {
    let (mut st, mut cmd, mut pad) = (Vec::new(), Vec::new(), Vec::new());
    for h in 0..spec.history {
        let t = i as i64 - spec.history as i64 + h as i64;
        let src = if t >= 0 {
            Some(t as usize)
        } else if spec.padding == Padding::Edge {
            Some(0)
        } else {
            None
        };
        for j in 0..JOINT_COUNT {
            st.push(src.map_or(0.0, |s| rec.ticks.joint_state[s][j] as f32));
            cmd.push(src.map_or(0.0, |s| rec.ticks.joint_command[s][j] as f32));
        }
        pad.push(t < 0);
    }
    let target = (i..i + spec.target)
        .flat_map(|t| rec.ticks.joint_command[t].iter().map(|&v| v as f32))
        .collect();
    // Every kept frame at or before the newest history tick, the newest K of them.
    let seen: Vec<u32> = match i {
        0 => Vec::new(),
        _ => (0..rec.frame_times_ns.len() as u32)
            .filter(|&f| rec.frame_times_ns[f as usize] <= rec.ticks.time_ns[i - 1])
            .collect(),
    };
    let shown = &seen[seen.len().saturating_sub(spec.image_history)..];
    let fill = match spec.padding {
        Padding::Edge => shown.first().copied(),
        Padding::Zeros => None,
    };
    let mut frames = vec![fill; spec.image_history - shown.len()];
    frames.extend(shown.iter().map(|&f| Some(f)));
    (st, cmd, target, pad, frames)
}

fn dataset(name: &str, format: &str) -> Arc<Dataset> {
    let dir = scratch(name);
    let out = dir.join(if format == "sqlite" { "d.sqlite" } else { "d" });
    import(&sample(), &out, format);
    Arc::new(Dataset::open(&out).unwrap())
}

#[test]
fn windows_equal_a_brute_force_reference() {
    let ds = dataset("windows_ref", "parquet");
    let rec = &ds.recordings()[0];
    let n = rec.ticks.len();
    for padding in [Padding::Zeros, Padding::Edge] {
        let spec = WindowSpec {
            padding,
            images: false,
            ..WindowSpec::default()
        };
        let w = Windows::new(ds.clone(), spec.clone()).unwrap();
        assert_eq!(w.len(), n - spec.target + 1);
        let mut rng = soccerdata::rng::SplitMix(7);
        let mut ticks: Vec<usize> = vec![0, 1, 4, 5, 6, 99, 100, 101, n - spec.target];
        ticks.extend((0..40).map(|_| rng.below((n - spec.target + 1) as u64) as usize));
        for i in ticks {
            let got = w.window(0, i).unwrap();
            let (st, cmd, target, pad, frames) = reference(rec, i, &spec);
            assert_eq!(got.joint_state, st, "tick {i}");
            assert_eq!(got.joint_command_history, cmd, "tick {i}");
            assert_eq!(got.target, target, "tick {i}");
            assert_eq!(got.pad, pad, "tick {i}");
            let times: Vec<Option<i64>> = frames
                .iter()
                .map(|f| f.map(|f| rec.frame_times_ns[f as usize]))
                .collect();
            assert_eq!(got.image_times_ns, times, "tick {i}");
            assert_eq!(got.tick_time_ns, rec.ticks.time_ns[i]);
        }
        assert!(w.window(0, n - spec.target + 1).is_err());
    }
    // No target, no "now": refused up front, not a panic at the last tick.
    let spec = WindowSpec {
        target: 0,
        ..WindowSpec::default()
    };
    assert!(matches!(
        Windows::new(ds.clone(), spec),
        Err(soccerdata::window::WindowError::EmptySpec)
    ));
}

#[test]
fn orientation_representations_agree() {
    let ds = dataset("windows_orient", "parquet");
    let at = |rep| {
        Windows::new(
            ds.clone(),
            WindowSpec {
                orientation: rep,
                images: false,
                ..WindowSpec::default()
            },
        )
        .unwrap()
        .window(0, 250)
        .unwrap()
    };
    let q = at(OrientationRep::Quaternion).orientation;
    let aa = at(OrientationRep::AxisAngle).orientation;
    let rp = at(OrientationRep::RollPitch).orientation;
    let five = at(OrientationRep::FiveD).orientation;
    for h in 0..100 {
        let (x, y, z, w) = (q[h * 4], q[h * 4 + 1], q[h * 4 + 2], q[h * 4 + 3]);
        let angle = (aa[h * 3].powi(2) + aa[h * 3 + 1].powi(2) + aa[h * 3 + 2].powi(2)).sqrt();
        assert!((angle - 2.0 * (x * x + y * y + z * z).sqrt().atan2(w)).abs() < 1e-5);
        assert!(
            (five[h * 5 + 3] - angle.sin()).abs() < 1e-5
                && (five[h * 5 + 4] - angle.cos()).abs() < 1e-5
        );
        let roll = (2.0 * (w * x + y * z)).atan2(1.0 - 2.0 * (x * x + y * y));
        assert!((rp[h * 2] - roll).abs() < 1e-5);
    }
}

#[test]
fn parquet_and_sqlite_serve_the_same_windows() {
    let pq = dataset("windows_pq", "parquet");
    let sq = dataset("windows_sq", "sqlite");
    let spec = WindowSpec {
        image_size: 96,
        ..WindowSpec::default()
    };
    let a = Windows::new(pq, spec.clone()).unwrap();
    let b = Windows::new(sq, spec).unwrap();
    assert_eq!(a.len(), b.len());
    for k in [0, 3, 57, 240, a.len() - 1] {
        let (x, y) = (a.get(k).unwrap(), b.get(k).unwrap());
        assert_eq!(x.tick_time_ns, y.tick_time_ns);
        assert_eq!(x.pad, y.pad);
        assert_eq!(x.image_times_ns, y.image_times_ns);
        assert_eq!(x.game_state, y.game_state);
        // SQLite stores angles shifted to [0, 2pi): equal up to that round trip.
        for (p, q) in x
            .joint_state
            .iter()
            .chain(&x.target)
            .zip(y.joint_state.iter().chain(&y.target))
        {
            assert!((p - q).abs() < 1e-6, "{p} vs {q}");
        }
        for (p, q) in x.orientation.iter().zip(&y.orientation) {
            assert!((p - q).abs() < 1e-6);
        }
        let mad: f64 = x
            .images
            .iter()
            .zip(&y.images)
            .map(|(p, q)| (*p as f64 - *q as f64).abs())
            .sum::<f64>()
            / x.images.len() as f64;
        assert!(
            mad < 4.0,
            "window {k}: images differ by {mad} on average (JPEG q90 vs raw)"
        );
    }
}

#[test]
fn python_reads_the_parquet_shards() {
    let dir = scratch("windows_pyarrow");
    let out = dir.join("d");
    import(&sample(), &out, "parquet");
    common::python("check_parquet.py", &[out.as_os_str()]);
}

#[test]
fn export_then_import_gives_the_same_ticks() {
    let dir = scratch("windows_export");
    let first = dir.join("first");
    import(&sample(), &first, "parquet");
    let ds = Dataset::open(&first).unwrap();
    let mcap = dir.join("exported.mcap");
    soccerdata::tools::export(&ds, 0, &mcap).unwrap();
    // Standard decoding of the exported file: every message decodes from its own schema,
    // with ours and with the independent Python readers.
    let bag = soccerdata::bag::Bag::open(&mcap).unwrap();
    assert!(bag.warnings().is_empty());
    let rec = &ds.recordings()[0];
    let changes = 1 + rec
        .ticks
        .game_state
        .windows(2)
        .filter(|w| w[0] != w[1])
        .count();
    let expected = serde_json::json!({
        "counts": {"/joint_states": rec.ticks.len(), "/DynamixelController/command": rec.ticks.len(),
                   "/imu/data": rec.ticks.len(), "/gamestate": changes,
                   "/camera/image_proc/compressed": rec.frame_times_ns.len()},
        "first_position": rec.ticks.joint_state[0].to_vec(),
    });
    // The viewer layout beside it: its panels and message paths checked against the
    // independently decoded messages.
    let layout = soccerdata::tools::layout_path(&mcap);
    assert_eq!(layout, dir.join("exported.layout.json"));
    common::python(
        "check_export.py",
        &[
            mcap.as_os_str(),
            std::ffi::OsStr::new(&expected.to_string()),
            layout.as_os_str(),
        ],
    );
    let second = dir.join("second");
    import(&mcap, &second, "parquet");
    let again = Dataset::open(&second).unwrap();
    let (a, b) = (&ds.recordings()[0], &again.recordings()[0]);
    assert_eq!(a.ticks.time_ns, b.ticks.time_ns);
    assert_eq!(a.ticks.joint_state, b.ticks.joint_state);
    assert_eq!(a.ticks.joint_command, b.ticks.joint_command);
    assert_eq!(a.ticks.game_state, b.ticks.game_state);
    for (p, q) in a.ticks.roll.iter().zip(&b.ticks.roll) {
        assert!((p - q).abs() < 1e-12);
    }
    assert_eq!(a.frame_times_ns, b.frame_times_ns);
}

#[test]
fn soccerdiffusions_own_sqlite_opens_with_angles_unshifted() {
    let ds = Arc::new(Dataset::open(shared("soccerdiffusion/bitbots_raw_2s.sqlite3")).unwrap());
    assert_eq!(ds.recordings().len(), 1);
    let rec = &ds.recordings()[0];
    assert_eq!(rec.ticks.len(), 100);
    assert_eq!(rec.frame_times_ns.len(), 19);
    for row in rec.ticks.joint_state.iter().chain(&rec.ticks.joint_command) {
        assert!(row
            .iter()
            .all(|a| *a > -std::f64::consts::PI && *a <= std::f64::consts::PI));
    }
    // Their first stored HeadPan is 3.14159... (shifted 0): unshifted it is 0.
    assert!(rec.ticks.joint_state[0][0].abs() < 1e-12);
    let w = Windows::new(
        ds.clone(),
        WindowSpec {
            target: 10,
            image_size: 64,
            ..WindowSpec::default()
        },
    )
    .unwrap();
    let win = w.window(0, 60).unwrap();
    assert_eq!(win.images.len(), 10 * 64 * 64 * 3);
    assert!(win.image_times_ns.iter().filter(|t| t.is_some()).count() >= 5);
}

#[test]
fn convert_both_ways_keeps_the_ticks() {
    let dir = scratch("windows_convert");
    let pq = dir.join("pq");
    import(&sample(), &pq, "parquet");
    let src = Dataset::open(&pq).unwrap();
    let sq = dir.join("c.sqlite");
    let w = soccerdata::store::create(&sq, soccerdata::store::Format::Sqlite, 90).unwrap();
    soccerdata::tools::copy_into(&src, w.as_ref(), false).unwrap();
    drop(w);
    let back = dir.join("back");
    let w = soccerdata::store::create(&back, soccerdata::store::Format::Parquet, 90).unwrap();
    soccerdata::tools::copy_into(&Dataset::open(&sq).unwrap(), w.as_ref(), false).unwrap();
    drop(w);
    let (a, b) = (
        &src.recordings()[0],
        &Dataset::open(&back).unwrap().recordings()[0].clone(),
    );
    assert_eq!(a.ticks.time_ns, b.ticks.time_ns);
    assert_eq!(a.frame_times_ns, b.frame_times_ns);
    for (x, y) in a.ticks.joint_state.iter().zip(&b.ticks.joint_state) {
        for j in 0..JOINT_COUNT {
            assert!((x[j] - y[j]).abs() < 1e-12);
        }
    }
}

#[test]
fn changing_a_frame_after_now_changes_no_window_at_or_before_it() {
    let dir = scratch("windows_frames_causal");
    let mut bag = soccerdata::synth::Fixture::new(dir.join("base.mcap"));
    bag.duration = 4.0;
    soccerdata::synth::write_fixture(&bag).unwrap();
    let open = |bag: &Path, name: &str| {
        let out = dir.join(name);
        import(bag, &out, "parquet");
        Arc::new(Dataset::open(&out).unwrap())
    };
    let base = open(&bag.output, "base");
    let frames = base.recordings()[0].frame_times_ns.clone();
    let spec = WindowSpec {
        image_size: 64,
        ..WindowSpec::default()
    };
    // A millisecond before a frame: the window whose newest tick is just before it must not
    // show it, the next one may.
    for k in [5, 17] {
        let after = (frames[k] - 1_000_000) as u64;
        let cut_s = k;
        let changed_bag = dir.join(format!("changed-{cut_s}.mcap"));
        // Invert the bottom rows of every raw frame published after the cut.
        common::rewrite_after(&bag.output, &changed_bag, after, |topic, data| {
            (topic.name == "/camera/image_proc").then(|| {
                let mut d = data.to_vec();
                let n = d.len();
                d[n - 40_000..].iter_mut().for_each(|b| *b = !*b);
                d
            })
        });
        let changed = open(&changed_bag, &format!("changed-{cut_s}"));
        let (a, b) = (
            Windows::new(base.clone(), spec.clone()).unwrap(),
            Windows::new(changed, spec.clone()).unwrap(),
        );
        let rec = &base.recordings()[0];
        let mut differs_later = false;
        for i in 1..a.len() {
            let (x, y) = (a.window(0, i).unwrap(), b.window(0, i).unwrap());
            assert_eq!(x.image_times_ns, y.image_times_ns, "tick {i}");
            if rec.ticks.time_ns[i - 1] as u64 <= after {
                assert!(
                    x.images == y.images,
                    "tick {i}: a frame after the cut before frame {cut_s} showed"
                );
            } else {
                differs_later |= x.images != y.images;
            }
        }
        assert!(differs_later, "the change from frame {cut_s} never showed");
    }
}
