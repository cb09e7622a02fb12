//! rosbag2 directories: `metadata.yaml` names the (possibly split) storage files.

use std::path::{Path, PathBuf};

use serde::Deserialize;

use super::BagError;

#[derive(Debug, Clone, Deserialize)]
struct MetadataFile {
    rosbag2_bagfile_information: Metadata,
}

/// The parts of `metadata.yaml` that reading needs and tests check against.
#[derive(Debug, Clone, Deserialize, Default)]
#[serde(default)]
pub struct Metadata {
    pub version: u32,
    pub storage_identifier: String,
    pub relative_file_paths: Vec<String>,
    pub message_count: u64,
    pub compression_format: String,
    pub compression_mode: String,
    pub topics_with_message_count: Vec<TopicCount>,
}

#[derive(Debug, Clone, Deserialize, Default)]
#[serde(default)]
pub struct TopicCount {
    pub message_count: u64,
    pub topic_metadata: TopicMetadata,
}

#[derive(Debug, Clone, Deserialize, Default)]
#[serde(default)]
pub struct TopicMetadata {
    pub name: String,
    #[serde(rename = "type")]
    pub type_name: String,
    pub serialization_format: String,
    /// YAML text of a list of profiles (up to Iron), or the list itself (from Jazzy on).
    pub offered_qos_profiles: serde_yaml::Value,
}

impl Metadata {
    /// Topics offered with transient-local durability (latched).
    pub fn latched_topics(&self) -> impl Iterator<Item = String> + '_ {
        self.topics_with_message_count
            .iter()
            .map(|t| &t.topic_metadata)
            .filter(|m| super::latched_profiles(&m.offered_qos_profiles))
            .map(|m| m.name.clone())
    }

    /// Reads `DIR/metadata.yaml`; a directory without one is not a bag we can trust.
    pub fn read_dir(dir: &Path) -> Result<Self, BagError> {
        let path = dir.join("metadata.yaml");
        let text = match std::fs::read_to_string(&path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                return Err(BagError::Metadata {
                    path: dir.to_path_buf(),
                    reason: "a directory without metadata.yaml is not a rosbag2 bag \
                             (pass its .mcap or .db3 files one by one, or run `ros2 bag reindex`)"
                        .into(),
                })
            }
            Err(source) => return Err(BagError::Io { path, source }),
        };
        let file: MetadataFile = serde_yaml::from_str(&text).map_err(|e| BagError::Metadata {
            path: path.clone(),
            reason: format!("not rosbag2 metadata: {e}"),
        })?;
        let meta = file.rosbag2_bagfile_information;
        if !meta.compression_format.is_empty() {
            return Err(BagError::Metadata {
                path,
                reason: format!(
                    "rosbag2 {} compression ({}) is not supported; decompress with `ros2 bag decompress`",
                    meta.compression_mode, meta.compression_format
                ),
            });
        }
        if meta.relative_file_paths.is_empty() {
            return Err(BagError::Metadata {
                path,
                reason: "metadata.yaml lists no files".into(),
            });
        }
        for f in &meta.relative_file_paths {
            if !dir.join(f).is_file() {
                return Err(BagError::Metadata {
                    path: path.clone(),
                    reason: format!("lists {f}, which is missing"),
                });
            }
        }
        Ok(meta)
    }

    /// The storage files, in order.
    pub fn files(&self, dir: &Path) -> Vec<PathBuf> {
        self.relative_file_paths
            .iter()
            .map(|f| dir.join(f))
            .collect()
    }
}
