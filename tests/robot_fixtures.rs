//! Bit-Bots-shaped bags from two independent writers decode to their ground truth exactly.

use crate::common;

use common::{cat, ground_truth, json_diff, shared};
use soccerdata::bag::Bag;

fn check(bag_path: &str, truth_path: &str) {
    let bag = Bag::open(shared(bag_path)).unwrap();
    assert!(bag.warnings().is_empty(), "{:?}", bag.warnings());
    let ours = cat(&bag);
    let truth = ground_truth(&shared(truth_path));
    assert_eq!(ours.len(), truth.len(), "{bag_path}: message count");
    for (i, (a, b)) in ours.iter().zip(&truth).enumerate() {
        if let Some(d) = json_diff("", a, b) {
            panic!("{bag_path}: message {i} differs at {d}");
        }
    }
}

#[test]
fn mcap_writer_2024_layout() {
    check(
        "robot/mcap_ros2_tiny_0.5s.mcap",
        "robot/mcap_ros2_tiny_0.5s.messages.ndjson",
    );
}

#[test]
fn mcap_writer_from_hcm_layout() {
    check(
        "robot/mcap_ros2_tiny_0.5s_jc2025.mcap",
        "robot/mcap_ros2_tiny_0.5s_jc2025.messages.ndjson",
    );
}

#[test]
fn mcap_writer_max_torques_layout() {
    check(
        "robot/mcap_ros2_tiny_0.5s_jc2026-04.mcap",
        "robot/mcap_ros2_tiny_0.5s_jc2026-04.messages.ndjson",
    );
}

#[test]
fn mcap_writer_kp_kd_layout() {
    check(
        "robot/mcap_ros2_tiny_0.5s_jchead.mcap",
        "robot/mcap_ros2_tiny_0.5s_jchead.messages.ndjson",
    );
}

#[test]
fn rosbags_writer_directory() {
    check(
        "robot/rosbags_tiny_0.5s",
        "robot/rosbags_tiny_0.5s/rosbags_tiny_0.5s.messages.ndjson",
    );
}

#[test]
fn four_layouts_carry_the_same_joint_commands() {
    use soccerdata::bag::{BagError, Filter, Flow, Projection};
    let mut all = Vec::new();
    for f in ["", "_jc2025", "_jc2026-04", "_jchead"] {
        let bag = Bag::open(shared(&format!("robot/mcap_ros2_tiny_0.5s{f}.mcap"))).unwrap();
        let topic = bag.topic("/DynamixelController/command").unwrap();
        let plan = topic.decoder.as_ref().unwrap();
        let p = Projection::new(plan, &["joint_names", "positions"]).unwrap();
        let mut out = p.output();
        let mut cmds = Vec::new();
        bag.read(&Filter::topics(["/DynamixelController/command"]), |m| {
            p.extract(m.data, &mut out).map_err(|e| m.error(e))?;
            let names: Vec<String> = out
                .texts(0, m.data)
                .map(|b| String::from_utf8_lossy(b).into_owned())
                .collect();
            cmds.push((m.publish_time, names, out.floats(1).to_vec()));
            Ok::<_, BagError>(Flow::Continue)
        })
        .unwrap();
        assert!(!cmds.is_empty());
        all.push(cmds);
    }
    for other in &all[1..] {
        assert_eq!(&all[0], other);
    }
}
