//! `manifest.json`: the index of a Parquet dataset. A recording exists when the manifest
//! lists it; the manifest is rewritten (atomically) only after the recording's files are
//! complete and renamed into place.

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::StoreError;
use crate::recording::RecordingMeta;

pub const MANIFEST: &str = "manifest.json";
/// 2: camera frames at their own times (`frames.parquet` alone); 1 also had
/// `images.parquet`, a 10 Hz grid of held frames, which is no longer read.
pub const FORMAT_VERSION: u32 = 2;

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Rates {
    pub ticks_hz: f64,
    /// The most frames kept per second (a faster camera is thinned to it).
    pub images_hz: f64,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct FrameFormat {
    pub width: u32,
    pub height: u32,
    pub encoding: String,
    pub jpeg_quality: u8,
}

/// Row counts of a recording's files.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq, Eq)]
pub struct Rows {
    pub ticks: u64,
    pub frames: u64,
}

/// Summary statistics the manifest promises (checked by readers and the interop test).
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
pub struct Stats {
    pub first_tick_ns: i64,
    pub last_tick_ns: i64,
    /// Per canonical joint: mean of the stored joint states (radians).
    pub joint_state_mean: Vec<f64>,
    pub joint_command_mean: Vec<f64>,
    /// Ticks per game state.
    pub game_state_ticks: std::collections::BTreeMap<String, u64>,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Entry {
    /// Directory under `recordings/`.
    pub path: String,
    pub rows: Rows,
    pub stats: Stats,
    /// The standing-still mask's rule and counts, once `soccerdata filter` has run.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub still: Option<super::still_mask::StillInfo>,
    /// Which backbone made `embedding.parquet`, once `soccerdata embed` has run.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub embedding: Option<super::embeddings::EmbeddingInfo>,
    #[serde(flatten)]
    pub meta: RecordingMeta,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Manifest {
    pub format: String,
    pub format_version: u32,
    pub rates: Rates,
    pub joints: Vec<String>,
    pub frames: FrameFormat,
    pub recordings: Vec<Entry>,
}

impl Manifest {
    pub fn new(jpeg_quality: u8) -> Self {
        Manifest {
            format: "soccerdata".into(),
            format_version: FORMAT_VERSION,
            rates: Rates {
                ticks_hz: crate::recording::TICK_HZ,
                images_hz: crate::recording::IMAGE_HZ,
            },
            joints: crate::joints::CANONICAL_JOINTS
                .iter()
                .map(|s| s.to_string())
                .collect(),
            frames: FrameFormat {
                width: crate::frame::STORED_SIZE,
                height: crate::frame::STORED_SIZE,
                encoding: "jpeg".into(),
                jpeg_quality,
            },
            recordings: Vec::new(),
        }
    }

    pub fn load(dir: &Path) -> Result<Self, StoreError> {
        let path = dir.join(MANIFEST);
        let text = std::fs::read_to_string(&path).map_err(StoreError::io(&path))?;
        let m: Manifest = serde_json::from_str(&text).map_err(|e| StoreError::Invalid {
            path: path.clone(),
            reason: format!("not a soccerdata manifest: {e}"),
        })?;
        if m.format_version > FORMAT_VERSION {
            return Err(StoreError::Invalid {
                path,
                reason: format!(
                    "format version {} is newer than this soccerdata ({FORMAT_VERSION})",
                    m.format_version
                ),
            });
        }
        Ok(m)
    }

    pub fn save(&self, dir: &Path) -> Result<(), StoreError> {
        let text = serde_json::to_vec_pretty(self).map_err(|e| StoreError::Invalid {
            path: dir.join(MANIFEST),
            reason: e.to_string(),
        })?;
        super::write_atomic(&dir.join(MANIFEST), &text)
    }
}
