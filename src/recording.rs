//! A resampled recording: what import produces and every store holds.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::joints::JOINT_COUNT;
pub use crate::resample::Anomalies;

/// The grid of joints, commands and IMU (DESIGN §3): one tick every 20 ms.
pub const TICK_HZ: f64 = 50.0;
/// The most camera frames kept per second: a faster camera is thinned to about this rate
/// (`FrameThinning`); a camera at or below it keeps every frame, each at its own time.
pub const IMAGE_HZ: f64 = 10.0;

/// Which camera frames are kept, decided one frame at a time in time order, so import and
/// the live engine keep the same frames: a frame is kept when at least `1 / IMAGE_HZ` less
/// a quarter of that has passed since the last kept one. A 10 Hz camera's jitter (a few
/// ms) never drops a frame; a 30 Hz camera keeps one in three, evenly.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FrameThinning {
    last_kept_ns: Option<i64>,
}

impl FrameThinning {
    /// The least time between two kept frames: 75 ms.
    pub const MIN_GAP_NS: i64 = (0.75e9 / IMAGE_HZ) as i64;

    /// Whether the frame at `time_ns` (not earlier than the last one offered) is kept.
    pub fn keep(&mut self, time_ns: i64) -> bool {
        let keep = self
            .last_kept_ns
            .is_none_or(|last| time_ns - last >= Self::MIN_GAP_NS);
        if keep {
            self.last_kept_ns = Some(time_ns);
        }
        keep
    }
}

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

/// One row of [`Ticks`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tick {
    pub time_ns: i64,
    pub joint_state: [f64; JOINT_COUNT],
    pub joint_command: [f64; JOINT_COUNT],
    pub orientation: [f64; 4],
    pub roll: f64,
    pub pitch: f64,
    pub game_state: GameState,
}

impl Ticks {
    pub fn len(&self) -> usize {
        self.time_ns.len()
    }

    pub fn is_empty(&self) -> bool {
        self.time_ns.is_empty()
    }

    /// Tick `k`.
    pub fn tick(&self, k: usize) -> Tick {
        Tick {
            time_ns: self.time_ns[k],
            joint_state: self.joint_state[k],
            joint_command: self.joint_command[k],
            orientation: self.orientation[k],
            roll: self.roll[k],
            pitch: self.pitch[k],
            game_state: self.game_state[k],
        }
    }

    pub fn push(&mut self, t: &Tick) {
        self.time_ns.push(t.time_ns);
        self.joint_state.push(t.joint_state);
        self.joint_command.push(t.joint_command);
        self.orientation.push(t.orientation);
        self.roll.push(t.roll);
        self.pitch.push(t.pitch);
        self.game_state.push(t.game_state);
    }

    /// Keeps the first `n` ticks.
    pub fn truncate(&mut self, n: usize) {
        self.time_ns.truncate(n);
        self.joint_state.truncate(n);
        self.joint_command.truncate(n);
        self.orientation.truncate(n);
        self.roll.truncate(n);
        self.pitch.truncate(n);
        self.game_state.truncate(n);
    }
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
    /// Rows stored: ticks for the 50 Hz modalities, kept camera frames for images.
    pub stored: Counts,
    /// Camera frames left out because the camera runs faster than `IMAGE_HZ`
    /// (`FrameThinning`); the others not stored lie outside the synchronized span.
    #[serde(default)]
    pub frames_thinned: u64,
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
    /// The kept camera frames' own times (their source time), ascending: frame `f` is the
    /// `f`-th kept frame.
    pub frame_times_ns: Vec<i64>,
    /// Per kept frame: its ordinal among the image topic's messages (what import reads in
    /// its second pass; empty for a recording loaded from a store).
    pub frame_ordinals: Vec<u64>,
}

impl Recording {
    /// How many kept frames lie at or before `time_ns`: the frames a window whose newest
    /// history tick is at `time_ns` may show are those below this index.
    pub fn frames_until(&self, time_ns: i64) -> usize {
        self.frame_times_ns.partition_point(|&t| t <= time_ns)
    }
}

#[cfg(test)]
mod tests {
    use super::FrameThinning;

    fn kept(times: impl Iterator<Item = i64>) -> Vec<i64> {
        let mut thin = FrameThinning::default();
        times.filter(|&t| thin.keep(t)).collect()
    }

    #[test]
    fn a_jittery_10_hz_camera_keeps_every_frame() {
        // 100 ms +- 4 ms.
        let times =
            (0..100i64).map(|k| k * 100_000_000 + [0, 4, -4, 3][k as usize % 4] * 1_000_000);
        assert_eq!(kept(times.clone()), times.collect::<Vec<_>>());
    }

    #[test]
    fn a_30_hz_camera_keeps_one_in_three() {
        let times: Vec<i64> = (0..90i64).map(|k| k * 1_000_000_000 / 30).collect();
        let want: Vec<i64> = times.iter().copied().step_by(3).collect();
        assert_eq!(kept(times.into_iter()), want);
    }

    #[test]
    fn a_repeated_stamp_is_kept_once() {
        assert_eq!(kept([0, 0, 100_000_000].into_iter()), vec![0, 100_000_000]);
    }
}
