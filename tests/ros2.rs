//! The live ROS 2 node over DDS on loopback: `play` publishes a held-out generated bag,
//! `drive` runs a trained policy on it, and Eclipse Cyclone DDS (Python `cyclonedds`, an
//! implementation independent of ours) records what `drive` publishes under ROS 2's topic
//! and type names. Everything runs in a network namespace the test makes (`unshare -rn`,
//! loopback up with multicast), so DDS discovery never leaves the machine.

mod common;

use std::path::{Path, PathBuf};

use common::{import_fixtures, in_netns, interpreter, read_json, scratch};
use soccerdata::synth::Fixture;

type J = serde_json::Value;

fn bin() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_soccerdata"))
}

fn fixture(dir: &Path, name: &str, seed: u64, walk_s: f64) -> Fixture {
    let mut f = Fixture::new(dir.join(name));
    f.duration = 12.0;
    f.walk_s = walk_s;
    f.seed = seed;
    f.images = soccerdata::synth::ImageKind::Raw;
    f
}

/// `tiny`, seeing three 32 px frames (the camera's raw 512x384 bgr8 frames over DDS).
fn image_config(dir: &Path) -> PathBuf {
    let mut c: J = serde_json::from_str(&common::cli(&["config", "tiny", "--json"])).unwrap();
    c["model"]["use_images"] = true.into();
    c["model"]["image_size"] = 32.into();
    c["model"]["image_history"] = 3.into();
    let path = dir.join("images.json");
    std::fs::write(&path, c.to_string()).unwrap();
    path
}

/// The script's steps: the recorder up first (it says when its readers exist), then
/// `drive` in the background (its environment prefixed with `drive_env`), then `play`
/// (waiting for drive's subscription to the IMU, which the recorder does not read), then
/// Ctrl-C to drive and the recorder.
fn session(
    model: &Path,
    bag: &Path,
    command_topic: &str,
    (drive_env, drive_args): (&str, &str),
    play: &str,
) -> String {
    let py = interpreter().display().to_string();
    let rec = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/python/dds_record.py")
        .display()
        .to_string();
    let bin = bin().display().to_string();
    format!(
        r#"
"{py}" "{rec}" rec.json rec.ready {command_topic} & rec=$!
while [ ! -e rec.ready ]; do sleep 0.05; done
{drive_env} "{bin}" drive "{model}" --profile bit-bots --json -o drive.mcap {drive_args} > drive.json 2> drive.err & drv=$!
{play}
kill -INT $drv
wait $drv
kill -INT $rec
wait $rec
"#,
        model = model.display(),
        play = play
            .replace("BIN", &format!("\"{bin}\""))
            .replace("BAG", &format!("\"{}\"", bag.display())),
    )
}

#[test]
fn drive_fed_by_play_publishes_the_policys_commands_at_50_hz() {
    let dir = scratch("ros2");
    // Train on one generated match; play another (held out).
    let ds = import_fixtures(&dir, &[fixture(&dir, "train.mcap", 1, 3.0)]);
    let held_out = fixture(&dir, "held-out.mcap", 2, 4.0);
    soccerdata::synth::write_fixture(&held_out).unwrap();
    let model = dir.join("model");
    common::cli(&[
        "train",
        &ds.display().to_string(),
        "--config",
        "tiny",
        "--max-steps",
        "200",
        "-o",
        &model.display().to_string(),
    ]);
    let replay: J = serde_json::from_str(&common::cli(&[
        "replay",
        &model.display().to_string(),
        &held_out.output.display().to_string(),
        "--profile",
        "bit-bots",
        "--json",
    ]))
    .unwrap();

    // 1. The whole bag, in real time; five sends of a command fail (the 100th to the
    // 104th), each retried.
    let run1 = dir.join("live");
    std::fs::create_dir_all(&run1).unwrap();
    in_netns(
        &run1,
        &session(
            &model,
            &held_out.output,
            "/policy/command",
            (
                "SOCCERDATA_FAIL_AT=write:/policy/command:100:5",
                "--command-topic /policy/command",
            ),
            "BIN play BAG --wait-for /imu/data --json > play.json 2> play.err",
        ),
        180,
    );
    let drive = read_json(&run1.join("drive.json"));
    let play = read_json(&run1.join("play.json"));
    let rec = read_json(&run1.join("rec.json"));
    eprintln!("replay: {replay}\ndrive: {drive}\nplay: {play}");
    let err = std::fs::read_to_string(run1.join("drive.err")).unwrap();
    assert!(err.contains("drive: waiting for"), "{err}");
    assert!(err.contains("Hz, latency p50"), "no status line: {err}");
    // The failed sends: counted, said once, retried; the node went on.
    assert_eq!(drive["write_errors"], 5, "{drive}");
    assert!(err.contains("failed on purpose"), "{err}");
    assert!(err.contains("commands failed to send"), "{err}");

    // What cyclonedds received is what drive says it published, value for value.
    let commands = rec["command"].as_array().unwrap();
    let published = drive["published"].as_u64().unwrap() as usize;
    assert!(published > 400, "{drive}");
    assert!(
        commands.len() + 10 >= published && commands.len() <= published,
        "cyclonedds got {} of {published}",
        commands.len()
    );
    let ours = soccerdata::bag::Bag::open(run1.join("drive.mcap")).unwrap();
    let mut logged = std::collections::BTreeMap::new();
    ours.read(
        &Default::default(),
        |m| -> Result<_, soccerdata::bag::BagError> {
            let v = m.decode()?.to_json(soccerdata::bag::BytesAs::Digest);
            logged.insert(m.log_time as i64, v["positions"].clone());
            Ok(soccerdata::bag::Flow::Continue)
        },
    )
    .unwrap();
    assert_eq!(logged.len(), published);
    let names: Vec<&str> = soccerdata::joints::CANONICAL_JOINTS.to_vec();
    for c in commands {
        let stamp = c["stamp_ns"].as_i64().unwrap();
        let want = logged
            .get(&stamp)
            .unwrap_or_else(|| panic!("no command logged at {stamp}"));
        assert_eq!(&c["positions"], want);
        let got: Vec<&str> = c["names"]
            .as_array()
            .unwrap()
            .iter()
            .map(|n| n.as_str().unwrap())
            .collect();
        assert_eq!(got, names);
        assert!(c["velocities"]
            .as_array()
            .unwrap()
            .iter()
            .all(|v| v == -1.0));
    }
    // 50 Hz: the stamps step by 20 ms (a late loop skips a tick, never bunches two).
    let stamps: Vec<i64> = commands
        .iter()
        .map(|c| c["stamp_ns"].as_i64().unwrap())
        .collect();
    let steps: Vec<i64> = stamps.windows(2).map(|w| w[1] - w[0]).collect();
    assert!(
        steps.iter().all(|s| s % 20_000_000 == 0 && *s > 0),
        "{steps:?}"
    );
    let exact = steps.iter().filter(|s| **s == 20_000_000).count();
    assert!(
        exact * 100 >= steps.len() * 90,
        "{exact} of {} steps are one tick",
        steps.len()
    );
    // Nothing before every input had a sample: the first command is for an instant after
    // play sent its first message.
    let first_sent = play["first_sent_ns"].as_i64().unwrap();
    assert!(commands[0]["stamp_ns"].as_i64().unwrap() > first_sent);
    // The executed commands score against the robot's as replay's do on the same bag.
    let (live, offline) = (
        drive["executed_mse"].as_f64().unwrap(),
        replay["executed_mse"].as_f64().unwrap(),
    );
    assert!(
        live < 2.0 * offline + 1e-4 && offline < 2.0 * live + 1e-4,
        "drive's executed MSE {live} against replay's {offline}"
    );
    // Diagnostics: one status a second, with the figures.
    let diag = rec["diagnostics"].as_array().unwrap();
    assert!(diag.len() >= 5, "{diag:?}");
    assert!(
        diag[2]["values"]["rate_hz"]
            .as_str()
            .unwrap()
            .parse::<f64>()
            .unwrap()
            > 40.0
    );

    // 2. A model that sees the camera, on a robot it alone commands (no commands played:
    // its own are the command history, starting from the robot's posture); joint states
    // stop 4 s in: the last command is held, and said so.
    let seeing = dir.join("model-images");
    common::cli(&[
        "train",
        &ds.display().to_string(),
        "--config",
        &image_config(&dir).display().to_string(),
        "--max-steps",
        "10",
        "-o",
        &seeing.display().to_string(),
    ]);
    let run2 = dir.join("stale");
    std::fs::create_dir_all(&run2).unwrap();
    in_netns(
        &run2,
        &session(
            &seeing,
            &held_out.output,
            "/DynamixelController/command",
            ("", "--stale-ms 100"),
            "BIN play BAG --exclude /joint_states --exclude /DynamixelController/command \
             --wait-for /imu/data > play.json 2> play.err & p=$!\n\
             BIN play BAG --topic /joint_states --duration 4 --wait-for /imu/data > play2.json 2> play2.err\n\
             wait $p",
        ),
        180,
    );
    let drive = read_json(&run2.join("drive.json"));
    let rec = read_json(&run2.join("rec.json"));
    eprintln!("stale: {drive}");
    assert_eq!(drive["command_topic"], "/DynamixelController/command");
    assert_eq!(
        drive["topics"]["joint_commands"],
        "/DynamixelController/command"
    );
    // Every camera frame before the stop went through the backbone once.
    assert!(drive["frames_encoded"].as_u64().unwrap() >= 100, "{drive}");
    let err = std::fs::read_to_string(run2.join("drive.err")).unwrap();
    assert!(err.contains("waiting for a publisher of"), "{err}");
    let held = drive["stale_input_ticks"].as_u64().unwrap();
    assert!(held > 200, "{drive}");
    let last_js = rec["joint_states"].as_array().unwrap().last().unwrap()["arrival_ns"]
        .as_i64()
        .unwrap();
    let after: Vec<&J> = rec["command"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|c| c["stamp_ns"].as_i64().unwrap() > last_js + 150_000_000)
        .collect();
    assert!(after.len() > 200, "{}", after.len());
    assert!(
        after
            .iter()
            .all(|c| c["positions"] == after[0]["positions"]),
        "commands moved on stale input"
    );
    let diag = rec["diagnostics"].as_array().unwrap();
    assert!(
        diag.iter().any(|d| d["level"] == 1),
        "no warning on stale input"
    );
    // 3. use_sim_time: a bag played twice as fast with its /clock drives the node on the
    // recording's time: commands stamped within the recording, 20 ms apart in its time.
    let run3 = dir.join("sim-time");
    std::fs::create_dir_all(&run3).unwrap();
    in_netns(
        &run3,
        &session(
            &model,
            &held_out.output,
            "/policy/command",
            ("", "--command-topic /policy/command --use-sim-time"),
            "BIN play BAG --clock 500 --rate 2 --wait-for /imu/data > play.json 2> play.err",
        ),
        180,
    );
    let drive = read_json(&run3.join("drive.json"));
    let rec = read_json(&run3.join("rec.json"));
    eprintln!("sim time: {drive}");
    let bag = soccerdata::bag::Bag::open(&held_out.output).unwrap();
    let (start, end) = bag.time_range().unwrap();
    let stamps: Vec<i64> = rec["command"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["stamp_ns"].as_i64().unwrap())
        .collect();
    assert!(stamps.len() > 400, "{} commands", stamps.len());
    assert!(
        stamps.iter().all(|&s| s >= start as i64 && s <= end as i64),
        "stamps outside the recording's time {start}..{end}"
    );
    let exact = stamps
        .windows(2)
        .filter(|w| w[1] - w[0] == 20_000_000)
        .count();
    assert!(
        exact * 100 >= (stamps.len() - 1) * 90,
        "{exact} of {} steps",
        stamps.len() - 1
    );
}

/// The inputs `drive` builds message by message are import's: fed a bag's messages in time
/// order, each tick of [`soccerdata::import::LiveInputs`] equals the imported recording's
/// tick at the same instant, every field.
#[test]
fn live_inputs_fed_message_by_message_equal_the_imported_ticks() {
    use soccerdata::import::{BagImport, ImportOptions, ImportProfile, LiveInputs};
    let dir = scratch("ros2-live-inputs");
    let mut f = fixture(&dir, "bag.mcap", 5, 3.0);
    f.images = soccerdata::synth::ImageKind::None;
    soccerdata::synth::write_fixture(&f).unwrap();
    let profile = ImportProfile::load("bit-bots").unwrap();
    let options = ImportOptions::default();
    let import = BagImport::open(&f.output, &profile, &options).unwrap();
    let want = &import.recordings[0].ticks;

    let bag = soccerdata::bag::Bag::open(&f.output).unwrap();
    let mut messages: Vec<(u64, usize, u64, Vec<u8>)> = Vec::new();
    bag.read(
        &Default::default(),
        |m| -> Result<_, soccerdata::bag::BagError> {
            let i = bag
                .topics()
                .iter()
                .position(|t| std::ptr::eq(t, m.topic))
                .unwrap();
            messages.push((m.publish_time, i, m.log_time, m.data.to_vec()));
            Ok(soccerdata::bag::Flow::Continue)
        },
    )
    .unwrap();
    messages.sort_by_key(|m| m.0);
    let mut live = LiveInputs::new(&f.output, bag.topics(), &profile, &options).unwrap();
    assert!(live.tick(0).is_err(), "a tick before any message");
    let mut next = 0;
    for (k, &t) in want.time_ns.iter().enumerate() {
        while next < messages.len() && messages[next].0 as i64 <= t {
            let (publish_time, i, log_time, data) = &messages[next];
            let m = soccerdata::bag::Message {
                topic: &bag.topics()[*i],
                log_time: *log_time,
                publish_time: *publish_time,
                sequence: 0,
                data,
                file: &f.output,
                offset: next as u64,
            };
            live.visit(&m).unwrap();
            next += 1;
        }
        let row = live.tick(t).unwrap_or_else(|w| panic!("tick {k}: {w}"));
        assert_eq!(row.joint_state[0], want.joint_state[k], "tick {k}");
        assert_eq!(row.joint_command[0], want.joint_command[k], "tick {k}");
        assert_eq!(row.orientation[0], want.orientation[k], "tick {k}");
        assert_eq!(
            (row.roll[0], row.pitch[0]),
            (want.roll[k], want.pitch[k]),
            "tick {k}"
        );
        assert_eq!(row.game_state[0], want.game_state[k], "tick {k}");
    }
    assert!(want.len() > 500);
}
