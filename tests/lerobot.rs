//! `soccerdata convert --to lerobot` read by LeRobot itself (lerobot 0.4.4 in the torch
//! venv, `tests/python/check_lerobot.py`): its `LeRobotDataset` loads the export offline and
//! gives our ticks row for row, our windows through `delta_timestamps`, our frames within
//! the codec's loss, and the statistics its own code computes; its Diffusion Policy trains
//! on it. Hostile: a non-empty target is refused without `--force`; a dataset without
//! frames exports without the video feature.

use crate::common;

use std::path::{Path, PathBuf};
use std::sync::Arc;

use common::{cli, import_fixtures, read_json, scratch, torch_python};
use serde_json::{json, Value};
use soccerdata::joints::CANONICAL_JOINTS;
use soccerdata::lerobot::game_state_code;
use soccerdata::store::Dataset;
use soccerdata::synth::{Fixture, ImageKind};
use soccerdata::window::{Padding, WindowSpec, Windows};

const HISTORY: usize = 100;
const TARGET: usize = 50;

fn bag(dir: &Path, name: &str, seed: u64, duration: f64, images: ImageKind) -> Fixture {
    let mut f = Fixture::new(dir.join(format!("{name}.mcap")));
    f.seed = seed;
    f.duration = duration;
    f.images = images;
    // The camera 30 ms behind the joints: rows before the first frame exist and are black.
    f.camera_offset_ms = 30.0;
    f
}

/// What soccerdata's own API gives for `ds`: per recording its ticks, windows at a few
/// ticks (2 s of history, 1 s of target, edge padding as LeRobot clamps), the stored frame
/// each row shows and the frames' RGB (written beside the JSON).
fn expected(ds_path: &Path, out: &Path, windows_per_episode: usize) -> PathBuf {
    let ds = Arc::new(Dataset::open(ds_path).unwrap());
    let spec = WindowSpec {
        history: HISTORY,
        target: TARGET,
        padding: Padding::Edge,
        images: false,
        ..WindowSpec::default()
    };
    let windows = Windows::new(ds.clone(), spec).unwrap();
    let mut episodes = Vec::new();
    let mut from = 0;
    for (r, rec) in ds.recordings().iter().enumerate() {
        let t = &rec.ticks;
        let n = t.len();
        let mut ws = Vec::new();
        // The first tick, ticks inside the padded start, and the last with a whole target.
        let last = n - TARGET;
        let mut ticks: Vec<usize> = vec![1, 2, 37, HISTORY, HISTORY + 1, last];
        ticks.extend((0..windows_per_episode).map(|k| 1 + k * (last - 1) / windows_per_episode));
        for i in ticks {
            let w = windows.window(r, i).unwrap();
            ws.push(json!({
                "tick": i,
                "state": w.joint_state,
                "command_history": w.joint_command_history,
                "target": w.target,
                "pad": w.pad,
            }));
        }
        let frame_of_row: Vec<i64> = t
            .time_ns
            .iter()
            .map(|&time| rec.frames_until(time) as i64 - 1)
            .collect();
        let frames_file = format!("frames-{r}.rgb");
        let mut raw = Vec::new();
        for f in 0..rec.frame_times_ns.len() {
            raw.extend_from_slice(&ds.frame_rgb(r, f as u32).unwrap().data);
        }
        std::fs::write(out.join(&frames_file), &raw).unwrap();
        episodes.push(json!({
            "ticks": n,
            "from_index": from,
            "state": t.joint_state,
            "action": t.joint_command,
            "orientation": t.orientation,
            "roll_pitch": t.roll.iter().zip(&t.pitch).map(|(r, p)| [*r, *p]).collect::<Vec<_>>(),
            "game_state": t.game_state.iter().map(|g| game_state_code(*g)).collect::<Vec<_>>(),
            "game_state_names": t.game_state.iter().map(|g| g.as_str()).collect::<Vec<_>>(),
            "frame_of_row": frame_of_row,
            "frames": rec.frame_times_ns.len(),
            "frames_file": frames_file,
            "size": soccerdata::frame::STORED_SIZE,
            "windows": ws,
        }));
        from += n;
    }
    let video = ds.recordings().iter().any(|r| !r.frame_times_ns.is_empty());
    let path = out.join("expected.json");
    let doc = json!({
        "robot_type": ds.recordings()[0].meta.robot,
        "joints": CANONICAL_JOINTS,
        "video": video,
        "history": HISTORY,
        "target": TARGET,
        // Every row's frame in the small export; every 7th in the larger.
        "frame_step": if from > 1000 { 7 } else { 1 },
        // A frame decoded from the MP4 against the one stored (the JPEG decoded).
        "psnr_floor": 30.0,
        "episodes": episodes,
    });
    std::fs::write(&path, serde_json::to_vec(&doc).unwrap()).unwrap();
    path
}

fn export(ds: &Path, out: &Path, extra: &[&str]) -> Value {
    let mut args = vec![
        "convert",
        ds.to_str().unwrap(),
        "--to",
        "lerobot",
        "-o",
        out.to_str().unwrap(),
        "--json",
    ];
    args.extend_from_slice(extra);
    serde_json::from_str(cli(&args).trim()).unwrap()
}

/// `convert --to lerobot` as a process of its own, `env` set: its output, succeeded or not.
fn convert(ds: &Path, out: &Path, extra: &[&str], env: &[(&str, &str)]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_soccerdata"))
        .args(["convert", ds.to_str().unwrap(), "--to", "lerobot", "-o"])
        .arg(out)
        .args(extra)
        .envs(env.iter().copied())
        .output()
        .unwrap()
}

fn check(root: &Path, expected: &Path) {
    torch_python(
        "check_lerobot.py",
        &[root.as_os_str(), expected.as_os_str()],
    );
}

#[test]
fn lerobot_loads_a_generated_match_with_its_camera_as_we_stored_it() {
    let dir = scratch("lerobot_match");
    let ds = import_fixtures(&dir, &[bag(&dir, "match", 3, 12.0, ImageKind::Jpeg)]);
    let out = dir.join("export");
    let report = export(&ds, &out, &[]);
    assert_eq!(report["episodes"], 1);
    assert!(report["black_frames"].as_u64().unwrap() >= 1, "{report}");
    assert_eq!(
        read_json(&out.join("meta/info.json"))["codebase_version"],
        "v3.0"
    );
    assert!(out
        .join("videos/observation.images.camera/chunk-000/file-000.mp4")
        .is_file());
    // Nothing of the export's scratch is left beside it or in it.
    assert!(!dir.join(".export.partial").exists());
    let expected = expected(&ds, &dir, 12);
    check(&out, &expected);
}

#[test]
fn lerobot_loads_a_dataset_of_several_recordings_as_episodes() {
    let dir = scratch("lerobot_multi");
    let ds = import_fixtures(
        &dir,
        &[
            bag(&dir, "first", 1, 6.0, ImageKind::Jpeg),
            bag(&dir, "second", 2, 8.0, ImageKind::Raw),
            bag(&dir, "third", 4, 5.0, ImageKind::Jpeg),
        ],
    );
    let out = dir.join("export");
    let report = export(&ds, &out, &[]);
    assert_eq!(report["episodes"], 3);
    let expected = expected(&ds, &dir, 6);
    check(&out, &expected);
    // All three episodes in one video file, one after the other (the check decodes each
    // episode's rows at its span in it).
    let videos = out.join("videos/observation.images.camera/chunk-000");
    assert_eq!(std::fs::read_dir(videos).unwrap().count(), 1);
}

#[test]
fn a_dataset_without_frames_exports_without_a_video_feature() {
    let dir = scratch("lerobot_no_frames");
    let ds = import_fixtures(&dir, &[bag(&dir, "blind", 5, 5.0, ImageKind::None)]);
    let out = dir.join("export");
    let report = export(&ds, &out, &[]);
    assert!(report["video"].is_null(), "{report}");
    let info = read_json(&out.join("meta/info.json"));
    assert!(info["video_path"].is_null());
    assert!(info["features"].get("observation.images.camera").is_none());
    assert!(!out.join("videos").exists());
    let expected = expected(&ds, &dir, 4);
    check(&out, &expected);
}

#[test]
fn an_export_into_a_non_empty_directory_is_refused_unless_forced() {
    let dir = scratch("lerobot_force");
    let ds = import_fixtures(&dir, &[bag(&dir, "blind", 6, 3.0, ImageKind::None)]);
    let out = dir.join("export");
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(out.join("notes.txt"), "mine").unwrap();
    let o = convert(&ds, &out, &[], &[]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("is not empty") && err.contains("--force"),
        "{err}"
    );
    assert_eq!(
        std::fs::read_to_string(out.join("notes.txt")).unwrap(),
        "mine"
    );
    // Forced: the old contents go, the export is whole.
    export(&ds, &out, &["--force"]);
    assert!(!out.join("notes.txt").exists());
    assert_eq!(read_json(&out.join("meta/info.json"))["total_episodes"], 1);
    // An empty directory needs no force.
    let empty = dir.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    export(&ds, &empty, &[]);
    assert!(empty.join("meta/stats.json").is_file());
}

#[test]
fn a_killed_export_leaves_the_earlier_one_whole() {
    let dir = scratch("lerobot_killed");
    let ds = import_fixtures(&dir, &[bag(&dir, "blind", 7, 3.0, ImageKind::None)]);
    let out = dir.join("export");
    // Killed before anything was there: nothing at the target.
    let killed = |point: &str| {
        let o = convert(&ds, &out, &["--force"], &[("SOCCERDATA_CRASH_AT", point)]);
        assert!(!o.status.success(), "{point}: the export was not killed");
    };
    killed("before-rename:2");
    assert!(!out.exists());
    export(&ds, &out, &[]);
    let before = std::fs::read(out.join("meta/info.json")).unwrap();
    // Killed writing its metadata, and at the swap itself: the old export stays whole.
    for point in ["before-rename:1", "before-rename:2", "lerobot-publish:1"] {
        killed(point);
        assert_eq!(
            std::fs::read(out.join("meta/info.json")).unwrap(),
            before,
            "{point}"
        );
        assert!(
            out.join("data/chunk-000/file-000.parquet").is_file(),
            "{point}"
        );
    }
    // The next export clears the killed one's scratch and publishes.
    export(&ds, &out, &["--force"]);
    assert!(!dir.join(".export.partial").exists());
}

#[test]
fn a_lerobot_diffusion_policy_trains_on_an_export() {
    let dir = scratch("lerobot_train");
    let ds = import_fixtures(&dir, &[bag(&dir, "match", 8, 8.0, ImageKind::Jpeg)]);
    let out = dir.join("export");
    export(&ds, &out, &[]);
    let losses = dir.join("losses.json");
    torch_python(
        "check_lerobot.py",
        &[
            out.as_os_str(),
            "--train".as_ref(),
            "40".as_ref(),
            losses.as_os_str(),
        ],
    );
    let l = read_json(&losses);
    assert_eq!(l["losses"].as_array().unwrap().len(), 40);
}
