//! The command-line contract (DESIGN §9) as scripts rely on it.

use crate::common;

use std::path::Path;

use common::{cli, ground_truth, json_diff, scratch, shared};
use serde_json::Value as J;

#[test]
fn info_json_has_the_contracted_fields() {
    let bag = shared("robot/rosbags_tiny_0.5s");
    let j: J = serde_json::from_str(&cli(&["info", bag.to_str().unwrap(), "--json"])).unwrap();
    for k in ["topics", "start_ns", "end_ns", "files", "compression"] {
        assert!(j.get(k).is_some(), "no {k}: {j}");
    }
    let topics = j["topics"].as_array().unwrap();
    assert_eq!(topics.len(), 7);
    for t in topics {
        assert!(
            t["topic"].is_string() && t["type"].is_string() && t["count"].is_u64(),
            "{t}"
        );
    }
    let total: u64 = topics.iter().map(|t| t["count"].as_u64().unwrap()).sum();
    assert_eq!(
        total,
        ground_truth(&shared(
            "robot/rosbags_tiny_0.5s/rosbags_tiny_0.5s.messages.ndjson"
        ))
        .len() as u64
    );
    assert!(j["start_ns"].as_u64().unwrap() <= j["end_ns"].as_u64().unwrap());
}

/// A one-off or latched topic's few messages are no rate: `/tf_static` is sent once and
/// latched, `/gamestate` latched at about 2 Hz (the offered QoS in the bag says so).
#[test]
fn info_says_once_and_latched_instead_of_a_rate() {
    let bag = shared("soccerdiffusion/bitbots_raw_2s.mcap");
    let text = cli(&["info", bag.to_str().unwrap()]);
    let line = |topic: &str| {
        text.lines()
            .find(|l| l.trim_start().starts_with(&format!("{topic} ")))
            .unwrap_or_else(|| panic!("no {topic} in {text}"))
            .to_string()
    };
    let tf_static = line("/tf_static");
    assert!(
        tf_static.contains(" once ") && tf_static.ends_with("(latched)"),
        "{tf_static}"
    );
    assert!(!tf_static.contains("Hz"), "{tf_static}");
    let game = line("/gamestate");
    assert!(
        game.contains(" Hz ") && game.ends_with("(latched)"),
        "{game}"
    );
    assert!(!line("/joint_states").contains("latched"));
    let j: J = serde_json::from_str(&cli(&["info", bag.to_str().unwrap(), "--json"])).unwrap();
    let topic = |name: &str| {
        j["topics"]
            .as_array()
            .unwrap()
            .iter()
            .find(|t| t["topic"] == name)
            .unwrap()
            .clone()
    };
    assert_eq!(topic("/tf_static")["rate_hz"], J::Null);
    assert_eq!(topic("/tf_static")["latched"], true);
    assert_eq!(topic("/joint_states")["latched"], false);
    assert!(topic("/joint_states")["rate_hz"].as_f64().unwrap() > 100.0);
}

#[test]
fn cat_json_prints_the_ground_truth_shape() {
    let bag = shared("robot/mcap_ros2_tiny_0.5s_jc2025.mcap");
    let out = cli(&["cat", bag.to_str().unwrap(), "--json"]);
    let truth = ground_truth(&shared("robot/mcap_ros2_tiny_0.5s_jc2025.messages.ndjson"));
    let lines: Vec<J> = out
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), truth.len());
    for (i, (a, b)) in lines.iter().zip(&truth).enumerate() {
        if let Some(d) = json_diff("", a, b) {
            panic!("line {i}: {d}");
        }
    }
    let some = cli(&[
        "cat",
        bag.to_str().unwrap(),
        "--topic",
        "/gamestate",
        "--limit",
        "1",
        "--json",
    ]);
    assert_eq!(some.lines().count(), 1);
    assert!(some.contains("\"/gamestate\""));
}

#[test]
fn window_and_stats_json_have_the_contracted_fields() {
    let dir = scratch("cli_window");
    let ds = dir.join("ds");
    let sample = Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/sample.mcap");
    cli(&[
        "import",
        "--profile",
        "bit-bots",
        "--no-images",
        "-o",
        ds.to_str().unwrap(),
        sample.to_str().unwrap(),
    ]);
    let w: J = serde_json::from_str(&cli(&[
        "window",
        ds.to_str().unwrap(),
        "--recording",
        "sample",
        "--index",
        "120",
        "--json",
    ]))
    .unwrap();
    for k in [
        "joint_state",
        "joint_command_history",
        "rotation",
        "game_state",
        "image_times_ns",
        "target",
        "pad",
        "tick_time_ns",
    ] {
        assert!(w.get(k).is_some(), "no {k}");
    }
    assert_eq!(w["joint_state"].as_array().unwrap().len(), 100);
    assert_eq!(w["joint_state"][0].as_array().unwrap().len(), 20);
    assert_eq!(w["target"].as_array().unwrap().len(), 10);
    assert_eq!(
        w["pad"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|p| p.as_bool() == Some(true))
            .count(),
        0
    );
    for row in w["joint_state"].as_array().unwrap() {
        for a in row.as_array().unwrap() {
            let a = a.as_f64().unwrap();
            assert!(a > -std::f64::consts::PI && a <= std::f64::consts::PI);
        }
    }
    let s: J = serde_json::from_str(&cli(&["stats", ds.to_str().unwrap(), "--json"])).unwrap();
    assert!(s["dataset"]["duration_minutes"]["total"].as_f64().unwrap() > 0.19);
    assert_eq!(s["recordings"].as_array().unwrap().len(), 1);
    // Pictures and reports to bare file names, in the working directory (a bare name once
    // failed after writing: its parent, "", could not be synced).
    let run = |args: &[&str]| common::cli_in(&dir, args);
    let ds = ds.to_str().unwrap();
    run(&["stats", ds, "--html", "report.html"]);
    assert!(std::fs::read_to_string(dir.join("report.html"))
        .unwrap()
        .contains("Timelines"));
    run(&[
        "window",
        ds,
        "--recording",
        "sample",
        "--index",
        "120",
        "--png",
        "w.png",
    ]);
    // No frames were imported: no row of frames in the picture.
    assert_eq!(
        image::image_dimensions(dir.join("w.png")).unwrap(),
        (1200, 56 + 130 + 34 + 5 * 170)
    );
}

/// Every name `fixture --help` offers parses, the defaults included (a lost name once made
/// `fixture` without `--command-layout` fail).
#[test]
fn fixture_takes_every_name_it_offers() {
    let dir = scratch("fixture_names");
    let out = dir.join("f.mcap");
    let out = out.to_str().unwrap();
    let mut runs: Vec<Vec<&str>> = vec![vec![]];
    for layout in ["2024", "2025-01", "2026-04", "head"] {
        runs.push(vec!["--command-layout", layout]);
    }
    for compression in ["none", "zstd", "lz4"] {
        runs.push(vec!["--compression", compression]);
    }
    for images in ["raw", "jpeg", "none"] {
        runs.push(vec!["--images", images]);
    }
    for task in ["walk", "visual-cue", "gestures"] {
        runs.push(vec!["--task", task]);
    }
    for extra in runs {
        let mut args = vec!["fixture", "--duration", "1", "-o", out];
        args.extend(&extra);
        cli(&args);
        let j: J = serde_json::from_str(&cli(&["info", out, "--json"])).unwrap();
        assert!(j["messages"].as_u64().unwrap() > 0, "{extra:?}: {j}");
    }
}

/// `config NAME --json` prints a config file that `train --config` would read back as the
/// same preset; a file's fields override its base; the summary counts the parameters.
#[test]
fn config_prints_presets_and_files_resolved() {
    let j: J = serde_json::from_str(&cli(&["config", "sd-larger", "--json"])).unwrap();
    assert_eq!(j["base"], "sd-larger");
    let m = &j["model"];
    assert_eq!(
        (m["hidden"].as_u64(), m["ff_mult"].as_u64()),
        (Some(512), Some(1))
    );
    assert_eq!(
        (m["heads"].as_u64(), m["image_heads"].as_u64()),
        (Some(4), Some(8))
    );
    assert_eq!(m["decoder_layers"].as_u64(), Some(8));
    assert_eq!(m["frame_channels"].as_u64(), Some(32));
    let dir = scratch("cli_config");
    let file = dir.join("mine.json");
    std::fs::write(
        &file,
        r#"{"base": "sd-default", "model": {"decoder_layers": 6}}"#,
    )
    .unwrap();
    let mine: J =
        serde_json::from_str(&cli(&["config", file.to_str().unwrap(), "--json"])).unwrap();
    assert_eq!(mine["model"]["decoder_layers"].as_u64(), Some(6));
    assert_eq!(mine["model"]["hidden"].as_u64(), Some(128));
    // The printed file reads back as itself.
    let again = dir.join("again.json");
    std::fs::write(&again, serde_json::to_string(&mine).unwrap()).unwrap();
    let back: J =
        serde_json::from_str(&cli(&["config", again.to_str().unwrap(), "--json"])).unwrap();
    assert_eq!(back, mine);
    let summary = cli(&["config", "tiny"]);
    assert!(
        summary.contains("parameters") && summary.contains("patches of 5"),
        "{summary}"
    );
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_soccerdata"))
        .args(["config", "no-such-preset"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("no-such-preset") && err.contains("sd-larger"),
        "{err}"
    );
}
