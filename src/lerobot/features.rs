//! What a LeRobot export holds, feature by feature (`meta/info.json`'s `features`), and the
//! rest of `info.json`.

use serde_json::{json, Value};

use crate::joints::CANONICAL_JOINTS;
use crate::recording::GameState;

/// LeRobot's codebase version this layout follows.
pub const CODEBASE_VERSION: &str = "v3.0";
/// Files per chunk folder, and the size a data or video file may grow to before the next
/// episode starts a new one (LeRobot's defaults).
pub const CHUNK_SIZE: u64 = 1000;
pub const DATA_FILE_MB: u64 = 100;
pub const VIDEO_FILE_MB: u64 = 200;
pub const DATA_PATH: &str = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet";
pub const VIDEO_PATH: &str = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4";

pub const STATE: &str = "observation.state";
pub const ACTION: &str = "action";
pub const ORIENTATION: &str = "observation.orientation";
pub const ROLL_PITCH: &str = "observation.roll_pitch";
pub const GAME_STATE: &str = "observation.game_state";
/// The one camera every recording has (whatever its topic was called).
pub const CAMERA: &str = "observation.images.camera";

/// Where the camera stands among the features: after the recorded ones, before LeRobot's
/// defaults (`timestamp` and the indices), as LeRobot orders a camera.
pub const CAMERA_AT: usize = 5;

/// The game states in the order of their codes in `observation.game_state`.
pub const GAME_STATES: [GameState; 4] = [
    GameState::Playing,
    GameState::Positioning,
    GameState::Stopped,
    GameState::Unknown,
];

/// A game state's code in `observation.game_state`.
pub fn game_state_code(g: GameState) -> i64 {
    GAME_STATES.iter().position(|s| *s == g).unwrap_or(3) as i64
}

/// The task of a row: one per game state (what the robot was asked to do then), so a
/// language-conditioned policy sees the referee's instruction.
pub fn task(g: GameState) -> String {
    match g {
        GameState::Playing => "Play robot soccer: the game is running (PLAYING).",
        GameState::Positioning => "Walk to your kick-off position (POSITIONING).",
        GameState::Stopped => "Stand and wait: the game is stopped (STOPPED).",
        GameState::Unknown => "Play robot soccer; the game state is unknown (UNKNOWN).",
    }
    .to_string()
}

/// Where a feature's values come from, in the order of the data files' columns.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Column {
    State,
    Action,
    Orientation,
    RollPitch,
    GameState,
    Timestamp,
    FrameIndex,
    EpisodeIndex,
    Index,
    TaskIndex,
}

impl Column {
    pub const ALL: [Column; 10] = [
        Column::State,
        Column::Action,
        Column::Orientation,
        Column::RollPitch,
        Column::GameState,
        Column::Timestamp,
        Column::FrameIndex,
        Column::EpisodeIndex,
        Column::Index,
        Column::TaskIndex,
    ];

    pub fn key(self) -> &'static str {
        match self {
            Column::State => STATE,
            Column::Action => ACTION,
            Column::Orientation => ORIENTATION,
            Column::RollPitch => ROLL_PITCH,
            Column::GameState => GAME_STATE,
            Column::Timestamp => "timestamp",
            Column::FrameIndex => "frame_index",
            Column::EpisodeIndex => "episode_index",
            Column::Index => "index",
            Column::TaskIndex => "task_index",
        }
    }

    /// Values per row.
    pub fn dims(self) -> usize {
        match self {
            Column::State | Column::Action => CANONICAL_JOINTS.len(),
            Column::Orientation => 4,
            Column::RollPitch => 2,
            _ => 1,
        }
    }

    /// float32 vectors, else one int64 (or, for the timestamp, one float32).
    pub fn is_vector(self) -> bool {
        matches!(
            self,
            Column::State | Column::Action | Column::Orientation | Column::RollPitch
        )
    }

    fn feature(self) -> Value {
        let names: Value = match self {
            Column::State | Column::Action => json!(CANONICAL_JOINTS),
            Column::Orientation => json!(["x", "y", "z", "w"]),
            Column::RollPitch => json!(["roll", "pitch"]),
            // One name for its one value; the codes are GAME_STATES' order (docs/lerobot.md).
            Column::GameState => json!(["game_state"]),
            _ => Value::Null,
        };
        let dtype = match self {
            c if c.is_vector() => "float32",
            Column::Timestamp => "float32",
            _ => "int64",
        };
        json!({"dtype": dtype, "shape": [self.dims()], "names": names})
    }
}

/// The camera's video: its size, codec and rate.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Video {
    pub width: u32,
    pub height: u32,
}

/// `meta/info.json`.
pub fn info(
    robot_type: &str,
    fps: u32,
    episodes: usize,
    frames: u64,
    tasks: usize,
    video: Option<Video>,
) -> Value {
    let mut features = serde_json::Map::new();
    for c in Column::ALL {
        features.insert(c.key().into(), c.feature());
    }
    if let Some(v) = video {
        let mut ordered = serde_json::Map::new();
        for (k, f) in features.iter().take(CAMERA_AT) {
            ordered.insert(k.clone(), f.clone());
        }
        ordered.insert(
            CAMERA.into(),
            json!({
                "dtype": "video",
                "shape": [v.height, v.width, 3],
                "names": ["height", "width", "channels"],
                "info": {
                    "video.height": v.height,
                    "video.width": v.width,
                    "video.codec": "h264",
                    "video.pix_fmt": "yuv420p",
                    "video.is_depth_map": false,
                    "video.fps": fps,
                    "video.channels": 3,
                    "has_audio": false,
                },
            }),
        );
        for (k, f) in features.iter().skip(CAMERA_AT) {
            ordered.insert(k.clone(), f.clone());
        }
        features = ordered;
    }
    json!({
        "codebase_version": CODEBASE_VERSION,
        "robot_type": robot_type,
        "total_episodes": episodes,
        "total_frames": frames,
        "total_tasks": tasks,
        "chunks_size": CHUNK_SIZE,
        "data_files_size_in_mb": DATA_FILE_MB,
        "video_files_size_in_mb": VIDEO_FILE_MB,
        "fps": fps,
        "splits": {"train": format!("0:{episodes}")},
        "data_path": DATA_PATH,
        "video_path": if video.is_some() { json!(VIDEO_PATH) } else { Value::Null },
        "features": features,
    })
}

/// A chunked file's path below the export: `data/chunk-000/file-003.parquet` and the like.
pub fn chunked(prefix: &str, chunk: u64, file: u64, ext: &str) -> String {
    format!("{prefix}/chunk-{chunk:03}/file-{file:03}.{ext}")
}

/// The (chunk, file) after `at`: files run up to [`CHUNK_SIZE`] a chunk.
pub fn next_file((chunk, file): (u64, u64)) -> (u64, u64) {
    if file + 1 == CHUNK_SIZE {
        (chunk + 1, 0)
    } else {
        (chunk, file + 1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn files_roll_into_the_next_chunk_after_a_thousand() {
        assert_eq!(next_file((0, 0)), (0, 1));
        assert_eq!(next_file((0, 999)), (1, 0));
        assert_eq!(
            chunked("data", 1, 7, "parquet"),
            "data/chunk-001/file-007.parquet"
        );
    }

    #[test]
    fn the_camera_comes_before_the_default_features() {
        let i = info(
            "Wolfgang-OP",
            50,
            2,
            100,
            1,
            Some(Video {
                width: 480,
                height: 480,
            }),
        );
        let keys: Vec<&String> = i["features"].as_object().unwrap().keys().collect();
        assert_eq!(keys[CAMERA_AT], CAMERA);
        assert_eq!(keys[CAMERA_AT + 1], "timestamp");
        assert_eq!(i["features"][STATE]["names"][19], "RAnkleRoll");
        assert!(info("x", 50, 0, 0, 0, None)["video_path"].is_null());
    }
}
