//! A resampled recording: what import produces and every store holds.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::joints::JOINT_COUNT;
pub use crate::resample::Anomalies;

/// The grid of joints, commands and IMU (DESIGN §3): one tick every 20 ms.
pub const TICK_HZ: f64 = 50.0;
/// The grid of camera frames: one every 100 ms.
pub const IMAGE_HZ: f64 = 10.0;
/// Ticks per image tick (5).
pub const TICKS_PER_IMAGE: i64 = (TICK_HZ / IMAGE_HZ) as i64;

/// The simplified game state (SoccerDiffusion's four).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "UPPERCASE")]
pub enum GameState {
    Playing,
    Positioning,
    Stopped,
    Unknown,
}

impl GameState {
    pub fn as_str(self) -> &'static str {
        match self {
            GameState::Playing => "PLAYING",
            GameState::Positioning => "POSITIONING",
            GameState::Stopped => "STOPPED",
            GameState::Unknown => "UNKNOWN",
        }
    }

    pub fn parse(s: &str) -> Option<Self> {
        Some(match s {
            "PLAYING" => GameState::Playing,
            "POSITIONING" => GameState::Positioning,
            "STOPPED" => GameState::Stopped,
            "UNKNOWN" => GameState::Unknown,
            _ => return None,
        })
    }
}

/// The 50 Hz grid: one row per tick.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Ticks {
    /// Absolute tick times, nanoseconds of the import's time source.
    pub time_ns: Vec<i64>,
    /// Radians, canonical joint order.
    pub joint_state: Vec<[f64; JOINT_COUNT]>,
    pub joint_command: Vec<[f64; JOINT_COUNT]>,
    /// (x, y, z, w) of (roll, pitch, yaw 0).
    pub orientation: Vec<[f64; 4]>,
    pub roll: Vec<f64>,
    pub pitch: Vec<f64>,
    pub game_state: Vec<GameState>,
}

impl Ticks {
    pub fn len(&self) -> usize {
        self.time_ns.len()
    }

    pub fn is_empty(&self) -> bool {
        self.time_ns.is_empty()
    }
}

/// The 10 Hz image grid on the same origin.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ImageTicks {
    pub time_ns: Vec<i64>,
    /// The held frame's own time; `None` before the first frame.
    pub source_time_ns: Vec<Option<i64>>,
    /// Index into the recording's unique frames.
    pub frame: Vec<Option<u32>>,
}

/// Per modality: how many samples went in and how many ticks came out.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Counts {
    pub joint_states: u64,
    pub joint_commands: u64,
    pub orientation: u64,
    pub images: u64,
    pub game_state: u64,
}

/// What happened to one recording during import.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ImportReport {
    /// Messages read per modality (within this recording's segment).
    pub input: Counts,
    /// Rows stored: ticks for the 50 Hz modalities, unique frames for images.
    pub stored: Counts,
    /// Messages dropped or skipped, by reason.
    pub dropped: BTreeMap<String, u64>,
    pub anomalies: Anomalies,
    /// `imu <topic>` or `tf <parent> -> <child>`.
    pub imu_source: String,
    pub duration_s: f64,
    /// Which segment of its bag this is (a backwards clock jump splits a bag), and of how many.
    pub segment: usize,
    pub segments: usize,
    pub warnings: Vec<String>,
}

/// Where a recording came from and how it was imported.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct RecordingMeta {
    /// Unique within a dataset: the bag's name, plus `-seg<N>` for later segments.
    pub name: String,
    pub source_files: Vec<String>,
    /// xxh3-128 of the bag's bytes (all files in order), hex.
    pub source_hash: String,
    pub source_bytes: u64,
    pub profile: String,
    pub team: String,
    pub robot: String,
    pub location: Option<String>,
    /// The first synchronized instant (tick 0), nanoseconds.
    pub t0_ns: i64,
    pub topics: BTreeMap<String, String>,
    pub team_color: Option<String>,
    /// The camera's size before resizing.
    pub camera_size: Option<(u32, u32)>,
    pub report: ImportReport,
}

/// A resampled recording.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Recording {
    pub meta: RecordingMeta,
    pub ticks: Ticks,
    pub images: ImageTicks,
    /// Times of the unique frames, in frame order.
    pub frame_times_ns: Vec<i64>,
    /// Per unique frame: its ordinal among the image topic's messages (what import reads in
    /// its second pass; empty for a recording loaded from a store).
    pub frame_ordinals: Vec<u64>,
}
