//! The simulated robot (`sim/`: MuJoCo and Eclipse Cyclone DDS in Python) and `record`, over
//! DDS on loopback inside a network namespace the test makes (`unshare -rn`, loopback up with
//! multicast), so discovery never leaves the machine. Verdicts are the simulation's ground
//! truth (the torso's pose), never what a controller says of itself.

mod common;

use std::path::{Path, PathBuf};

use common::{in_netns, interpreter, read_json, scratch};
use soccerdata::recording::GameState;

type J = serde_json::Value;

fn sim(script: &str) -> String {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("sim")
        .join(script);
    format!("\"{}\" \"{}\"", interpreter().display(), path.display())
}

fn helper() -> String {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/python/sim_send.py");
    format!("\"{}\" \"{}\"", interpreter().display(), path.display())
}

/// One of these tests at a time: each runs in real time (or a multiple of it) on a
/// machine's worth of cores, and a controller that shares them with another test's
/// simulation acts later than it would alone. What they measure is the robot's, not the load's.
fn one_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    static SIM: std::sync::Mutex<()> = std::sync::Mutex::new(());
    SIM.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

fn bin() -> String {
    format!("\"{}\"", env!("CARGO_BIN_EXE_soccerdata"))
}

/// One try per direction in `dir`'s `table.json` and `episodes.jsonl`: each with its fall
/// detected and `outcome` counted `want` times.
fn one_try_each(dir: &Path, outcome: &str, want: u64) {
    let table = read_json(&dir.join("table.json"));
    let episodes = lines(&dir.join("episodes.jsonl"));
    assert_eq!(episodes.len(), 4, "{episodes:?}");
    for d in ["front", "back", "left", "right"] {
        let row = &table["table"][d];
        assert_eq!(row[outcome], want, "{d}: {row}\n{episodes:?}");
        assert_eq!(row["fall_detected"], 1, "{d}: {row}");
    }
}

fn lines(path: &Path) -> Vec<J> {
    std::fs::read_to_string(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

/// The expert (the team's fall detection and stand-up keyframes, its own node) stands the
/// robot up after a push in each direction, on a randomised robot, at the first try. On the
/// simulation's clock (`/clock`, every message stamped with it; three times real time), so
/// a loaded machine slows the world and the expert together rather than the one against
/// the other.
#[test]
fn the_expert_recovers_from_a_push_in_each_direction() {
    let _one = one_at_a_time();
    let dir = scratch("sim-expert");
    in_netns(
        &dir,
        &format!(
            r#"
{expert} --ready expert.ready --events events.jsonl 2> expert.err & ex=$!
while [ ! -e expert.ready ]; do sleep 0.05; done
{robot} --push front,back,left,right --tries 1 --seed 9001 --randomise --clock --speed 3 --log episodes.jsonl --json > table.json 2> robot.err
kill -INT $ex
wait $ex
"#,
            expert = sim("expert_node.py"),
            robot = sim("robot_node.py"),
        ),
        300,
    );
    one_try_each(&dir, "success", 1);
    let events: Vec<String> = lines(&dir.join("events.jsonl"))
        .iter()
        .map(|e| e["event"].as_str().unwrap().to_string())
        .collect();
    assert!(events.iter().any(|e| e == "stand_up_front"), "{events:?}");
    assert!(events.iter().any(|e| e == "stand_up_back"), "{events:?}");
    assert!(
        events.iter().any(|e| e.starts_with("turning_back_")),
        "{events:?}"
    );
}

/// The closed loop through the deployment path: the trained policy committed in
/// `fixtures/sim-teacher` (trained on `sim/demos.sh`'s seeds, single pushes and second
/// pushes; 40/40 in docs/sim.md's table), run by `soccerdata drive` in real time as on the
/// robot, on the simulation's clock, stands the robot up after a push in each direction
/// (seed 46: never a demonstration's), judged from the torso's pose; a retry counts, a try
/// it never gets up from does not. A change to the live node, the engine, the player or
/// the inputs that breaks the policy shows here. (The one-step student is not the one run
/// here: its front recovery is the weak one, docs/sim.md.)
#[test]
fn the_trained_policy_stands_the_robot_up_in_each_direction() {
    let _one = one_at_a_time();
    let dir = scratch("sim-policy");
    let policy = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("fixtures/sim-teacher");
    in_netns(
        &dir,
        &format!(
            r#"
{bin} drive "{policy}" --profile bit-bots --use-sim-time --json > drive.json 2> drive.err & dr=$!
{robot} --push front,back,left,right --tries 1 --seed 46 --randomise --clock --wait-for-commands --log episodes.jsonl --json > table.json 2> robot.err
kill -INT $dr
wait $dr
"#,
            bin = bin(),
            policy = policy.display(),
            robot = sim("robot_node.py"),
        ),
        300,
    );
    one_try_each(&dir, "failure", 0);
    let drive = read_json(&dir.join("drive.json"));
    assert_eq!(
        drive["command_topic"], "/DynamixelController/command",
        "{drive}"
    );
    assert!(drive["published"].as_u64().unwrap() > 1500, "{drive}");
}

/// The physics is not a fake: pushed with no one commanding it, the robot falls and stays
/// down; a command past a joint's limit is clipped to the limit, not obeyed.
#[test]
fn the_robot_left_alone_stays_down_and_out_of_range_commands_are_clipped() {
    let _one = one_at_a_time();
    let dir = scratch("sim-alone");
    in_netns(
        &dir,
        &format!(
            r#"
{robot} --push back --tries 1 --seed 9002 --time-limit 8 --log alone.jsonl --json > alone.json 2> robot.err
{robot} --duration 4 --ready robot.ready --sent sent.jsonl --json > clipped.json 2>> robot.err & rb=$!
while [ ! -e robot.ready ]; do sleep 0.05; done
{send} command HeadPan 3.0 3
wait $rb
"#,
            robot = sim("robot_node.py"),
            send = helper(),
        ),
        300,
    );
    let alone = &lines(&dir.join("alone.jsonl"))[0];
    assert_eq!(alone["outcome"], "failure", "{alone}");
    assert!(!alone["fall_detected"].as_bool().unwrap(), "{alone}");
    assert!(alone["final_torso_up"].as_f64().unwrap() < 0.5, "{alone}");

    let clipped = read_json(&dir.join("clipped.json"));
    assert!(
        clipped["clipped_commands"].as_u64().unwrap() > 10,
        "{clipped}"
    );
    let pan: Vec<f64> = lines(&dir.join("sent.jsonl"))
        .iter()
        .map(|s| s["position"][0].as_f64().unwrap())
        .collect();
    let highest = pan.iter().cloned().fold(f64::MIN, f64::max);
    // HeadPan's range is +-2.356 rad (3 pi / 4): the head turned to the limit and rests
    // there (the limit is a stiff constraint, so it may touch a hundredth past), not at 3.
    let last = pan[pan.len() - 1];
    assert!(highest > 2.3, "the head never turned: {highest}");
    assert!(
        highest < 2.3562 + 0.05,
        "the head went past its limit: {highest}"
    );
    assert!(
        (last - 2.3562).abs() < 0.015,
        "the head did not rest at its limit: {last}"
    );
}

/// `record` of a live session (the robot and the expert): every joint state the robot sent, in order, readable by the
/// `mcap` and `mcap-ros2-support` readers, a latched message sent before the recorder joined
/// kept; imported with `--profile bit-bots`, each tick holds the 20 joints of the last
/// message recorded at or before it, and an orientation.
#[test]
fn record_of_a_live_session_reimports_to_the_messages_sent() {
    let _one = one_at_a_time();
    let dir = scratch("sim-record");
    in_netns(
        &dir,
        &format!(
            r#"
{send} latched latched.ready & la=$!
{expert} --ready expert.ready 2> expert.err & ex=$!
while [ ! -e latched.ready ] || [ ! -e expert.ready ]; do sleep 0.05; done
{robot} --duration 9 --ready robot.ready --sent sent.jsonl 2> robot.err & rb=$!
while [ ! -e robot.ready ]; do sleep 0.05; done
{bin} record -o live.mcap --duration 5 --json > record.json 2> record.err
wait $rb
kill $la $ex
wait $la $ex || true
"#,
            send = helper(),
            expert = sim("expert_node.py"),
            robot = sim("robot_node.py"),
            bin = bin(),
        ),
        300,
    );
    let report = read_json(&dir.join("record.json"));
    assert!(
        report["topics"]["/joint_states"].as_u64().unwrap() > 300,
        "{report}"
    );
    assert!(
        report["topics"]["/imu/data"].as_u64().unwrap() > 300,
        "{report}"
    );
    let commands = report["topics"]["/DynamixelController/command"].as_u64();
    assert!(commands.unwrap() > 150, "{report}");
    let bag = dir.join("live.mcap");
    let sent = dir.join("sent.jsonl");
    common::python("check_record.py", &[bag.as_os_str(), sent.as_os_str()]);

    use soccerdata::import::{BagImport, ImportOptions, ImportProfile};
    let profile = ImportProfile::load("bit-bots").unwrap();
    let import = BagImport::open(&bag, &profile, &ImportOptions::default()).unwrap();
    assert_eq!(import.recordings.len(), 1);
    let ticks = &import.recordings[0].ticks;
    assert!(ticks.len() > 200, "{} ticks", ticks.len());

    // Each recorded joint state: when it was recorded, and what the robot sent.
    let by_stamp: std::collections::HashMap<i64, Vec<f64>> = lines(&sent)
        .iter()
        .map(|s| {
            let p = s["position"].as_array().unwrap();
            let p: Vec<f64> = p.iter().map(|v| v.as_f64().unwrap()).collect();
            (s["stamp_ns"].as_i64().unwrap(), p)
        })
        .collect();
    let recorded = recorded_joint_states(&bag);
    for k in 0..ticks.len() {
        let t = ticks.time_ns[k];
        let Some((_, stamp)) = recorded.iter().rev().find(|(at, _)| *at <= t) else {
            continue;
        };
        let want = &by_stamp[stamp];
        assert_eq!(&ticks.joint_state[k][..], &want[..], "tick {k}");
        assert!(ticks.roll[k].is_finite() && ticks.pitch[k].is_finite());
        assert!(
            ticks.joint_command[k].iter().all(|v| v.is_finite()),
            "tick {k}"
        );
        // Standing: upright within a few degrees.
        assert!(
            ticks.roll[k].abs() < 0.1 && ticks.pitch[k].abs() < 0.15,
            "tick {k}"
        );
        assert!(
            matches!(
                ticks.game_state[k],
                GameState::Playing | GameState::Positioning
            ),
            "tick {k}"
        );
    }
    assert_eq!(ticks.game_state[ticks.len() - 1], GameState::Playing);
}

/// (publish time, header stamp) of every `/joint_states` message in `bag`, in file order.
fn recorded_joint_states(bag: &Path) -> Vec<(i64, i64)> {
    use soccerdata::bag::{Bag, BagError, BytesAs, Flow};
    let bag = Bag::open(bag).unwrap();
    let mut out = Vec::new();
    bag.read(&Default::default(), |m| -> Result<_, BagError> {
        if m.topic.name == "/joint_states" {
            let v = m.decode()?.to_json(BytesAs::Digest);
            let s = &v["header"]["stamp"];
            let stamp = s["sec"].as_i64().unwrap() * 1_000_000_000 + s["nanosec"].as_i64().unwrap();
            out.push((m.publish_time as i64, stamp));
        }
        Ok(Flow::Continue)
    })
    .unwrap();
    out
}
