//! Standing-still detection against generated recordings with known phases, and statistics
//! against counts taken straight from the SQLite tables.

use crate::common;

use std::path::Path;
use std::sync::Arc;

use common::{cli, scratch};
use soccerdata::still::{still_mask, StillRule};
use soccerdata::store::Dataset;
use soccerdata::synth::{self, Fixture, ImageKind, Motion};
use soccerdata::window::{WindowSpec, Windows};

fn bag(dir: &Path, name: &str, seconds: f64, seed: u64) -> Fixture {
    let mut a = Fixture::new(dir.join(name));
    a.duration = seconds;
    a.images = ImageKind::None;
    a.seed = seed;
    a.walk_s = 3.0;
    a.stand_s = 5.0;
    synth::write_fixture(&a).unwrap();
    a
}

#[test]
fn still_windows_are_flagged_and_moving_ones_are_not() {
    let dir = scratch("still_truth");
    let args = bag(&dir, "phases.mcap", 48.0, 3);
    let ds_path = dir.join("ds");
    cli(&[
        "import",
        "--profile",
        "bit-bots",
        "-o",
        ds_path.to_str().unwrap(),
        args.output.to_str().unwrap(),
    ]);
    let ds = Arc::new(Dataset::open(&ds_path).unwrap());
    let rec = &ds.recordings()[0];
    let rule = StillRule::default();
    let mask = still_mask(&rec.ticks.joint_command, &rule);
    let motion = Motion::with_phases(args.seed, args.walk_s, args.stand_s);
    let secs = |k: usize| (rec.ticks.time_ns[k] - args.start_ns() as i64) as f64 / 1e9;
    let (mut still, mut still_hit, mut moving, mut moving_hit) = (0, 0, 0, 0);
    for (i, &flagged) in mask
        .iter()
        .enumerate()
        .take(rec.ticks.len() + 1 - rule.target)
    {
        let (a, b) = (
            secs(i.saturating_sub(rule.history)),
            secs(i + rule.target - 1),
        );
        // Truth from the synthetic robot: standing throughout (commands are held up to 10 ms
        // and jittered 5 ms, hence the margin), or walking for at least 0.2 s of the span.
        let steps: Vec<f64> = (0..=200)
            .map(|s| a - 0.02 + (b - a + 0.02) * s as f64 / 200.0)
            .collect();
        let standing = steps.iter().all(|&t| motion.standing(t));
        let walking = steps.iter().filter(|&&t| !motion.standing(t)).count() as f64
            / steps.len() as f64
            * (b - a)
            >= 0.2;
        if standing {
            still += 1;
            still_hit += flagged as usize;
        } else if walking {
            moving += 1;
            moving_hit += flagged as usize;
        }
    }
    eprintln!(
        "still windows flagged: {still_hit}/{still}; moving windows flagged: {moving_hit}/{moving}"
    );
    assert!(
        still > 500 && moving > 500,
        "{still} still, {moving} moving windows"
    );
    assert!(
        still_hit as f64 >= 0.99 * still as f64,
        "{still_hit} of {still} still windows flagged"
    );
    assert!(
        moving_hit as f64 <= 0.01 * moving as f64,
        "{moving_hit} of {moving} moving windows flagged"
    );

    // `filter` stores the mask; the window server then leaves those windows out.
    let out = cli(&["filter", ds_path.to_str().unwrap(), "--json"]);
    let j: serde_json::Value = serde_json::from_str(&out).unwrap();
    let flagged = mask.iter().filter(|s| **s).count();
    assert_eq!(j["still_windows"].as_u64().unwrap() as usize, flagged);
    let all = Windows::new(
        ds.clone(),
        WindowSpec {
            images: false,
            ..WindowSpec::default()
        },
    )
    .unwrap();
    let moving_only = Windows::new(
        Arc::new(Dataset::open(&ds_path).unwrap()),
        WindowSpec {
            images: false,
            skip_still: true,
            ..WindowSpec::default()
        },
    )
    .unwrap();
    assert_eq!(moving_only.len(), all.len() - flagged);
    for k in 0..moving_only.len() {
        let (_, tick) = moving_only.position(k).unwrap();
        assert!(!mask[tick]);
    }
}

#[test]
fn skipping_still_windows_needs_a_stored_mask() {
    let dir = scratch("still_missing");
    let args = bag(&dir, "m.mcap", 4.0, 1);
    let ds = dir.join("ds");
    cli(&[
        "import",
        "--profile",
        "bit-bots",
        "-o",
        ds.to_str().unwrap(),
        args.output.to_str().unwrap(),
    ]);
    let err = Windows::new(
        Arc::new(Dataset::open(&ds).unwrap()),
        WindowSpec {
            skip_still: true,
            ..WindowSpec::default()
        },
    )
    .err()
    .unwrap();
    assert!(err.to_string().contains("soccerdata filter"), "{err}");
}

#[test]
fn statistics_equal_counts_taken_from_the_tables() {
    let dir = scratch("stats_counts");
    let db = dir.join("d.sqlite");
    for (i, (secs, event)) in [
        (3.0, "RoboCup2024"),
        (5.5, "RoboCup2024"),
        (4.0, "GermanOpen2025"),
    ]
    .iter()
    .enumerate()
    {
        let args = bag(&dir, &format!("r{i}.mcap"), *secs, i as u64 + 1);
        cli(&[
            "import",
            "--profile",
            "bit-bots",
            "--format",
            "sqlite",
            "--location",
            event,
            "-o",
            db.to_str().unwrap(),
            args.output.to_str().unwrap(),
        ]);
    }
    let stats: serde_json::Value =
        serde_json::from_str(&cli(&["stats", db.to_str().unwrap(), "--json"])).unwrap();
    let conn = rusqlite::Connection::open(&db).unwrap();
    let count = |sql: &str, id: i64| -> f64 {
        conn.query_row(sql, [id], |r| r.get::<_, i64>(0)).unwrap() as f64
    };
    let mut minutes = Vec::new();
    let mut per_event: std::collections::BTreeMap<String, Vec<f64>> = Default::default();
    let mut images = 0.0;
    for id in 1..=3 {
        let ticks = count(
            "SELECT count(*) FROM JointStates WHERE recording_id = ?1",
            id,
        );
        assert_eq!(
            ticks,
            count("SELECT count(*) FROM Rotation WHERE recording_id = ?1", id)
        );
        let m = ticks / 50.0 / 60.0;
        minutes.push(m);
        let loc: String = conn
            .query_row("SELECT location FROM Recording WHERE _id = ?1", [id], |r| {
                r.get(0)
            })
            .unwrap();
        per_event.entry(loc).or_default().push(m);
        images += count("SELECT count(*) FROM Image WHERE recording_id = ?1", id);
    }
    let total: f64 = minutes.iter().sum();
    let mean = total / 3.0;
    let sd = (minutes.iter().map(|m| (m - mean).powi(2)).sum::<f64>() / 2.0).sqrt();
    let d = &stats["dataset"]["duration_minutes"];
    let close = |a: &serde_json::Value, b: f64| (a.as_f64().unwrap() - b).abs() < 1e-9;
    assert!(close(&d["total"], total) && close(&d["mean"], mean) && close(&d["sd"], sd));
    assert!(close(
        &d["min"],
        minutes.iter().copied().fold(f64::MAX, f64::min)
    ));
    assert!(close(
        &d["max"],
        minutes.iter().copied().fold(0.0, f64::max)
    ));
    let ticks_total: f64 = minutes.iter().map(|m| m * 3000.0).sum();
    assert!(close(
        &stats["dataset"]["samples"]["joint_state"],
        ticks_total
    ));
    assert!(close(&stats["dataset"]["samples"]["image"], images));
    assert!(close(
        &stats["dataset"]["samples"]["total"],
        images + 4.0 * ticks_total
    ));
    for (event, ms) in per_event {
        let t = &stats["by_event"][&event];
        assert_eq!(
            t["recordings"].as_u64().unwrap() as usize,
            ms.len(),
            "{event}"
        );
        assert!(close(&t["duration_minutes"]["total"], ms.iter().sum()));
    }
    assert_eq!(stats["recordings"].as_array().unwrap().len(), 3);
    // The HTML report is one file with its plots inline.
    let html = dir.join("report.html");
    cli(&[
        "stats",
        db.to_str().unwrap(),
        "--html",
        html.to_str().unwrap(),
    ]);
    let page = std::fs::read_to_string(&html).unwrap();
    assert!(
        page.matches("<svg").count() >= 24,
        "durations, 20 joints, game states, timelines, still"
    );
    for joint in soccerdata::joints::CANONICAL_JOINTS {
        assert!(page.contains(&format!(">{joint}<")), "{joint}'s histogram");
    }
    // A timeline per recording: its name and three lanes.
    let timelines = &page[page.find("Timelines").expect("the timelines")..];
    let timelines = &timelines[..timelines.find("</figure>").unwrap()];
    for r in stats["recordings"].as_array().unwrap() {
        assert!(timelines.contains(r["name"].as_str().unwrap()));
    }
    for lane in ["game state", "standing still", "frames"] {
        assert_eq!(timelines.matches(&format!(">{lane}<")).count(), 3, "{lane}");
    }
    // Each recording's commonest game state has a run in its row.
    for r in stats["recordings"].as_array().unwrap() {
        let states = r["game_state_ticks"].as_object().unwrap();
        let (top, _) = states
            .iter()
            .max_by_key(|(_, n)| n.as_u64().unwrap())
            .unwrap();
        let name = r["name"].as_str().unwrap();
        let row = &timelines[timelines.find(name).unwrap()..];
        let row = &row[..row[1..].find("font-size=\"12\">").unwrap_or(row.len() - 1)];
        assert!(row.contains(&format!("<title>{top} ")), "{name}: {top}");
    }
    assert!(
        !page.contains("http://") && !page.contains("https://"),
        "self-contained"
    );
}
