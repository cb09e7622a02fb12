//! A stored recording back to a ROS 2 MCAP (JointState, the Bit-Bots JointCommand, Imu,
//! CompressedImage, GameState; schemas embedded) that standard tools decode and that
//! re-imports with the `bit-bots` profile to the same ticks.

use std::borrow::Cow;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use super::layout::{foxglove_layout, Topics};
use crate::bag::values::{floats, header, joint_names, quaternion};
use crate::bag::{BagWriter, MsgLibrary, Value, WriteError, WriterOptions};
use crate::frame::encode_jpeg;
use crate::joints::JOINT_COUNT;
use crate::recording::GameState;
use crate::store::Dataset;
use crate::store::Format;

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ExportError {
    #[error(transparent)]
    Write(#[from] WriteError),
    #[error(transparent)]
    Store(#[from] crate::store::StoreError),
    #[error("{path}: frame {frame} of recording {recording}: {source}")]
    Frame {
        path: PathBuf,
        recording: String,
        frame: usize,
        source: crate::frame::FrameError,
    },
    #[error("{path}: no recording {index} (has {count})")]
    NoRecording {
        path: PathBuf,
        index: usize,
        count: usize,
    },
}

/// The Bit-Bots game_state value for a simplified state (what the bit-bots profile maps back).
fn game_state_code(g: GameState) -> u64 {
    match g {
        GameState::Playing => 3,
        GameState::Positioning => 1,
        GameState::Stopped => 0,
        GameState::Unknown => 255,
    }
}

/// The topics an export writes.
const TOPICS: Topics = Topics {
    joint_states: "/joint_states",
    commands: "/DynamixelController/command",
    imu: "/imu/data",
    camera: "/camera/image_proc/compressed",
    game_state: "/gamestate",
};

/// Writes recording `r` of `dataset` to `out` (through a temporary name), and beside it a
/// viewer layout ([`layout_path`]) that opens it in Foxglove or Lichtblick.
pub fn export(dataset: &Dataset, r: usize, out: &Path) -> Result<u64, ExportError> {
    let rec = dataset
        .recordings()
        .get(r)
        .ok_or_else(|| ExportError::NoRecording {
            path: dataset.path().to_path_buf(),
            index: r,
            count: dataset.recordings().len(),
        })?;
    let lib = MsgLibrary::with_paths(&[]);
    let mut w = BagWriter::create(out, &WriterOptions::new("soccerdata-export"))?;
    let mut add = |topic: &str, ty: &str| w.add_topic(&lib, topic, ty, &BTreeMap::new());
    let joint_states = add(TOPICS.joint_states, "sensor_msgs/msg/JointState")?;
    let commands = add(TOPICS.commands, "bitbots_msgs/msg/JointCommand")?;
    let imu = add(TOPICS.imu, "sensor_msgs/msg/Imu")?;
    let camera = add(TOPICS.camera, "sensor_msgs/msg/CompressedImage")?;
    let gamestate = add(
        TOPICS.game_state,
        "game_controller_hl_interfaces/msg/GameState",
    )?;
    // Messages are written in time order, frames interleaved at their own times.
    let mut events: Vec<(i64, u8, usize)> = Vec::new();
    for k in 0..rec.ticks.len() {
        events.push((rec.ticks.time_ns[k], 0, k));
    }
    for f in 0..rec.frame_times_ns.len() {
        events.push((rec.frame_times_ns[f], 1, f));
    }
    events.sort();
    let mut last_game = None;
    for (t, kind, i) in events {
        let t = t.max(0) as u64;
        if kind == 1 {
            let jpeg = match dataset.format() {
                Format::Parquet => dataset.frame_bytes(r, i as u32)?.to_vec(),
                Format::Sqlite => {
                    encode_jpeg(&dataset.frame_rgb(r, i as u32)?, 90).map_err(|source| {
                        ExportError::Frame {
                            path: dataset.path().to_path_buf(),
                            recording: rec.meta.name.clone(),
                            frame: i,
                            source,
                        }
                    })?
                }
            };
            let v = Value::Struct(vec![
                ("header", header(t, "camera_optical_frame")),
                (
                    "format",
                    Value::String(Cow::Borrowed("rgb8; jpeg compressed rgb8")),
                ),
                ("data", Value::Bytes(&jpeg)),
            ]);
            w.write(camera, t, t, &v)?;
            continue;
        }
        let tk = &rec.ticks;
        let js = Value::Struct(vec![
            ("header", header(t, "")),
            ("name", joint_names(0..JOINT_COUNT)),
            ("position", floats(tk.joint_state[i])),
        ]);
        w.write(joint_states, t, t, &js)?;
        let cmd = Value::Struct(vec![
            ("header", header(t, "")),
            ("joint_names", joint_names(0..JOINT_COUNT)),
            ("positions", floats(tk.joint_command[i])),
        ]);
        w.write(commands, t, t, &cmd)?;
        let q = tk.orientation[i];
        let orientation = Value::Struct(vec![
            ("header", header(t, "imu_frame")),
            ("orientation", quaternion(q)),
        ]);
        w.write(imu, t, t, &orientation)?;
        let g = tk.game_state[i];
        if last_game != Some(g) {
            let v = Value::Struct(vec![
                ("header", header(t, "")),
                ("game_state", Value::UInt(game_state_code(g))),
            ]);
            w.write(gamestate, t, t, &v)?;
            last_game = Some(g);
        }
    }
    let written = w.counts().values().sum();
    w.finish()?;
    let layout = serde_json::to_vec_pretty(&foxglove_layout(&TOPICS))
        .map_err(|e| crate::store::StoreError::io(out)(std::io::Error::other(e)))?;
    crate::store::write_atomic(&layout_path(out), &layout)?;
    Ok(written)
}

/// Where [`export`] writes the viewer layout for `out`: `match.mcap` -> `match.layout.json`.
pub fn layout_path(out: &Path) -> PathBuf {
    out.with_extension("layout.json")
}
