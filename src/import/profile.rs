//! Import profiles (`importers/*.toml`): which topics a team records, how its joints are
//! named, how its game state maps to ours. Adding a team means adding a file, not code.

use std::collections::BTreeMap;
use std::path::Path;

use serde::Deserialize;

use super::ImportError;
use crate::joints::CANONICAL_JOINTS;

/// Which timestamp orders the samples.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, serde::Serialize)]
pub enum TimeSource {
    #[serde(rename = "publish_time")]
    PublishTime,
    #[serde(rename = "log_time")]
    LogTime,
    #[serde(rename = "header.stamp")]
    HeaderStamp,
}

/// Where the torso orientation comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum ImuSourceRule {
    /// The IMU topic if the bag has it, else tf.
    Auto,
    Imu,
    Tf,
}

#[derive(Debug, Clone, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct Topics {
    pub joint_states: Vec<String>,
    pub joint_commands: Vec<String>,
    #[serde(default)]
    pub imu: Vec<String>,
    #[serde(default)]
    pub images: Vec<String>,
    #[serde(default)]
    pub tf: Vec<String>,
    #[serde(default)]
    pub game_state: Vec<String>,
}

#[derive(Debug, Clone, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct ImuRule {
    pub source: ImuSourceRule,
    pub tf_parent: String,
    pub tf_child: String,
}

#[derive(Debug, Clone, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct GameStateRule {
    /// The integer field holding the state.
    pub field: String,
    /// A boolean field that makes the state STOPPED when true.
    #[serde(default)]
    pub penalized_field: Option<String>,
    pub playing: Vec<i64>,
    pub positioning: Vec<i64>,
    pub stopped: Vec<i64>,
}

/// One team's import profile.
#[derive(Debug, Clone, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct ImportProfile {
    pub name: String,
    pub team: String,
    pub robot: String,
    pub time_source: TimeSource,
    pub topics: Topics,
    pub imu: ImuRule,
    /// Recorded joint name -> canonical name.
    pub joints: BTreeMap<String, String>,
    pub game_state: GameStateRule,
}

/// Profiles shipped in `importers/`, built in.
const SHIPPED: &[(&str, &str)] = &[
    ("bit-bots", include_str!("../../importers/bit-bots.toml")),
    (
        "generic-ros2",
        include_str!("../../importers/generic-ros2.toml"),
    ),
];

impl ImportProfile {
    /// A shipped profile by name, or a profile file by path.
    pub fn load(name_or_path: &str) -> Result<Self, ImportError> {
        if let Some((_, text)) = SHIPPED.iter().find(|(n, _)| *n == name_or_path) {
            return Self::parse(name_or_path, text);
        }
        let path = Path::new(name_or_path);
        if path.is_file() {
            let text = std::fs::read_to_string(path).map_err(|e| ImportError::Profile {
                profile: name_or_path.to_string(),
                reason: e.to_string(),
            })?;
            return Self::parse(name_or_path, &text);
        }
        Err(ImportError::Profile {
            profile: name_or_path.to_string(),
            reason: format!(
                "no such profile (shipped: {}; or give a path to a .toml file)",
                SHIPPED
                    .iter()
                    .map(|(n, _)| *n)
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        })
    }

    /// Parses and checks a profile: unknown keys and incomplete mappings are refused.
    pub fn parse(origin: &str, text: &str) -> Result<Self, ImportError> {
        let err = |reason: String| ImportError::Profile {
            profile: origin.to_string(),
            reason,
        };
        let profile: ImportProfile = toml::from_str(text).map_err(|e| err(e.to_string()))?;
        for (recorded, canonical) in &profile.joints {
            if !CANONICAL_JOINTS.contains(&canonical.as_str()) {
                return Err(err(format!(
                    "[joints] maps `{recorded}` to `{canonical}`, which is not a canonical joint ({})",
                    CANONICAL_JOINTS.join(" ")
                )));
            }
        }
        for canonical in CANONICAL_JOINTS {
            if !profile.joints.values().any(|c| c == canonical) {
                return Err(err(format!(
                    "[joints] maps no recorded name to `{canonical}`"
                )));
            }
        }
        if profile.topics.joint_states.is_empty() {
            return Err(err("[topics] joint_states lists no topic".into()));
        }
        if profile.topics.joint_commands.is_empty() {
            return Err(err("[topics] joint_commands lists no topic".into()));
        }
        let needs = match profile.imu.source {
            ImuSourceRule::Imu => profile.topics.imu.is_empty().then_some("imu"),
            ImuSourceRule::Tf => profile.topics.tf.is_empty().then_some("tf"),
            ImuSourceRule::Auto => (profile.topics.imu.is_empty() && profile.topics.tf.is_empty())
                .then_some("imu or tf"),
        };
        if let Some(what) = needs {
            return Err(err(format!(
                "[imu] source needs [topics] {what}, which lists no topic"
            )));
        }
        Ok(profile)
    }

    /// The canonical index of a recorded joint name.
    pub fn joint_index(&self, recorded: &str) -> Option<usize> {
        let canonical = self.joints.get(recorded)?;
        CANONICAL_JOINTS.iter().position(|c| c == canonical)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_profiles_parse() {
        for (name, _) in SHIPPED {
            let p = ImportProfile::load(name).unwrap();
            assert_eq!(p.joint_index("HeadTilt"), Some(1));
        }
    }

    #[test]
    fn unknown_keys_and_missing_mappings_are_named() {
        let text = include_str!("../../importers/bit-bots.toml");
        let e = ImportProfile::parse("x", &text.replace("time_source", "time_sauce")).unwrap_err();
        assert!(e.to_string().contains("time_sauce"), "{e}");
        let e = ImportProfile::parse("x", &text.replace("RKnee = \"RKnee\"\n", "")).unwrap_err();
        assert!(e.to_string().contains("RKnee"), "{e}");
        let e = ImportProfile::parse("x", &text.replace("LKnee = \"LKnee\"", "LKnee = \"Knee\""))
            .unwrap_err();
        assert!(e.to_string().contains("Knee"), "{e}");
        assert!(ImportProfile::load("no-such-team").is_err());
    }
}
