//! A viewer layout for an exported recording (Foxglove's layout JSON, which Lichtblick
//! reads too): the camera, the game state's transitions, the orientation, and the joint
//! states and commands by body part, so the exported MCAP opens ready to look at.

use serde_json::{json, Value};

use crate::joints::CANONICAL_JOINTS;

/// The exported recording's topics the layout shows.
pub struct Topics<'a> {
    pub joint_states: &'a str,
    pub commands: &'a str,
    pub imu: &'a str,
    pub camera: &'a str,
    pub game_state: &'a str,
}

/// Body parts and their joints (indices into the canonical order), one plot each.
const PARTS: [(&str, &str, std::ops::Range<usize>); 5] = [
    ("head", "Plot!head", 0..2),
    ("left arm", "Plot!left-arm", 2..5),
    ("right arm", "Plot!right-arm", 5..8),
    ("left leg", "Plot!left-leg", 8..14),
    ("right leg", "Plot!right-leg", 14..20),
];

fn path(value: String, label: String) -> Value {
    json!({ "value": value, "enabled": true, "timestampMethod": "receiveTime", "label": label })
}

fn plot(title: &str, paths: Vec<Value>) -> Value {
    json!({
        "foxglovePanelTitle": title,
        "paths": paths,
        "showXAxisLabels": true,
        "showYAxisLabels": true,
        "showLegend": true,
        "legendDisplay": "floating",
        "showPlotValuesInLegend": false,
        "isSynced": true,
        "xAxisVal": "timestamp",
        "sidebarDimension": 240
    })
}

fn split(direction: &str, first: Value, second: Value, percent: u32) -> Value {
    json!({ "direction": direction, "first": first, "second": second, "splitPercentage": percent })
}

/// The layout for a recording exported with `topics`.
pub fn foxglove_layout(topics: &Topics) -> Value {
    let mut panels = serde_json::Map::new();
    for (title, id, joints) in PARTS {
        let mut paths = Vec::new();
        for j in joints {
            let name = CANONICAL_JOINTS[j];
            paths.push(path(
                format!("{}.position[{j}]", topics.joint_states),
                format!("{name} state"),
            ));
            paths.push(path(
                format!("{}.positions[{j}]", topics.commands),
                format!("{name} command"),
            ));
        }
        panels.insert(id.to_string(), plot(title, paths));
    }
    let orientation = ["x", "y"]
        .iter()
        .map(|c| {
            path(
                format!("{}.orientation.{c}", topics.imu),
                format!("orientation {c}"),
            )
        })
        .collect();
    panels.insert(
        "Plot!orientation".into(),
        plot(
            "orientation (quaternion x ~ roll/2, y ~ pitch/2)",
            orientation,
        ),
    );
    panels.insert(
        "Image!camera".into(),
        json!({ "foxglovePanelTitle": "camera", "imageMode": { "imageTopic": topics.camera } }),
    );
    panels.insert(
        "StateTransitions!game-state".into(),
        json!({
            "foxglovePanelTitle": "game state",
            "paths": [{ "value": format!("{}.game_state", topics.game_state), "timestampMethod": "receiveTime" }],
            "isSynced": true
        }),
    );
    let left = split(
        "column",
        json!("Image!camera"),
        split(
            "column",
            json!("StateTransitions!game-state"),
            json!("Plot!orientation"),
            35,
        ),
        50,
    );
    let legs = split("row", json!("Plot!left-leg"), json!("Plot!right-leg"), 50);
    let upper = split(
        "row",
        json!("Plot!left-arm"),
        split("row", json!("Plot!right-arm"), json!("Plot!head"), 50),
        33,
    );
    json!({
        "configById": panels,
        "globalVariables": {},
        "userNodes": {},
        "playbackConfig": { "speed": 1.0 },
        "layout": split("row", left, split("column", legs, upper, 55), 33)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ids(node: &Value, out: &mut Vec<String>) {
        match node {
            Value::String(id) => out.push(id.clone()),
            _ => {
                ids(&node["first"], out);
                ids(&node["second"], out);
            }
        }
    }

    #[test]
    fn every_panel_is_placed_once_and_every_joint_is_plotted() {
        let topics = Topics {
            joint_states: "/js",
            commands: "/cmd",
            imu: "/imu",
            camera: "/cam",
            game_state: "/gs",
        };
        let layout = foxglove_layout(&topics);
        let mut placed = Vec::new();
        ids(&layout["layout"], &mut placed);
        let mut configured: Vec<String> = layout["configById"]
            .as_object()
            .map(|o| o.keys().cloned().collect())
            .unwrap_or_default();
        placed.sort();
        configured.sort();
        assert_eq!(placed, configured);
        let labels: Vec<String> = layout["configById"]
            .as_object()
            .into_iter()
            .flat_map(|o| o.values())
            .flat_map(|p| p["paths"].as_array().cloned().unwrap_or_default())
            .filter_map(|p| p["label"].as_str().map(String::from))
            .collect();
        for (j, name) in CANONICAL_JOINTS.iter().enumerate() {
            assert!(labels.contains(&format!("{name} state")), "{name}");
            assert!(labels.contains(&format!("{name} command")), "{name}");
            let text = layout.to_string();
            assert!(text.contains(&format!("/js.position[{j}]")));
            assert!(text.contains(&format!("/cmd.positions[{j}]")));
        }
        assert_eq!(
            layout["configById"]["Image!camera"]["imageMode"]["imageTopic"],
            "/cam"
        );
    }
}
