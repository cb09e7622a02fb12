//! A stored recording back to a ROS 2 MCAP (JointState, the Bit-Bots JointCommand, Imu,
//! CompressedImage, GameState; schemas embedded) that standard tools decode and that
//! re-imports with the `bit-bots` profile to the same ticks.

use std::borrow::Cow;
use std::collections::BTreeMap;
use std::path::Path;

use crate::bag::values::{floats, header, joint_names, quaternion};
use crate::bag::{DecodePlan, MsgLibrary, Value};
use crate::frame::encode_jpeg;
use crate::joints::JOINTS;
use crate::recording::GameState;
use crate::store::dataset::Dataset;
use crate::store::Format;

#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    #[error("mcap: {0}")]
    Mcap(#[from] mcap::McapError),
    #[error("{0}")]
    Io(#[from] std::io::Error),
    #[error("{0}")]
    Bag(#[from] crate::bag::BagError),
    #[error("{0}")]
    Store(#[from] crate::store::StoreError),
    #[error("cdr: {0}")]
    Cdr(#[from] crate::bag::CdrError),
    #[error("{0}")]
    Other(String),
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

/// An MCAP writer for `out`'s temporary name, as every export writes it.
fn writer(tmp: &Path) -> Result<mcap::Writer<std::io::BufWriter<std::fs::File>>, ExportError> {
    Ok(mcap::WriteOptions::new()
        .profile("ros2")
        .library("soccerdata-export")
        .compression(Some(mcap::Compression::Zstd))
        .create(std::io::BufWriter::new(std::fs::File::create(tmp)?))?)
}

/// Closes the writer, syncs and renames the temporary file into place.
fn finish(
    mut w: mcap::Writer<std::io::BufWriter<std::fs::File>>,
    tmp: &Path,
    out: &Path,
) -> Result<(), ExportError> {
    w.finish()?;
    let file = w.into_inner().into_inner().map_err(|e| e.into_error())?;
    file.sync_all()?;
    std::fs::rename(tmp, out)?;
    Ok(())
}

/// Joint commands (canonical order, radians) as Bit-Bots `JointCommand`s on `topic`, one
/// per time: what `soccerdata replay` executed, for viewing beside the original bag.
pub fn write_commands(
    out: &Path,
    topic: &str,
    times_ns: &[i64],
    commands: &[[f64; JOINTS]],
) -> Result<u64, ExportError> {
    let lib = MsgLibrary::with_paths(&[]);
    let ty = "bitbots_msgs/msg/JointCommand";
    let tmp = out.with_extension("mcap.partial");
    let mut w = writer(&tmp)?;
    let schema = w.add_schema(ty, "ros2msg", lib.schema_text(ty)?.as_bytes())?;
    let id = w.add_channel(schema, topic, "cdr", &BTreeMap::new())?;
    let plan = DecodePlan::compile(&lib.registry, ty)?;
    for (k, (&t, c)) in times_ns.iter().zip(commands).enumerate() {
        let t = t.max(0) as u64;
        let v = Value::Struct(vec![
            ("header", header(t, "")),
            ("joint_names", joint_names(0..JOINTS)),
            ("positions", floats(*c)),
        ]);
        w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: id,
                sequence: k as u32 + 1,
                log_time: t,
                publish_time: t,
            },
            &plan.encode(&v)?,
        )?;
    }
    finish(w, &tmp, out)?;
    Ok(times_ns.len() as u64)
}

/// Writes recording `r` of `dataset` to `out` (through a temporary name).
pub fn export(dataset: &Dataset, r: usize, out: &Path) -> Result<u64, ExportError> {
    let rec = dataset
        .recordings()
        .get(r)
        .ok_or_else(|| ExportError::Other(format!("no recording {r}")))?;
    let lib = MsgLibrary::with_paths(&[]);
    let tmp = out.with_extension("mcap.partial");
    let mut w = writer(&tmp)?;
    let streams = [
        ("/joint_states", "sensor_msgs/msg/JointState"),
        (
            "/DynamixelController/command",
            "bitbots_msgs/msg/JointCommand",
        ),
        ("/imu/data", "sensor_msgs/msg/Imu"),
        (
            "/camera/image_proc/compressed",
            "sensor_msgs/msg/CompressedImage",
        ),
        ("/gamestate", "game_controller_hl_interfaces/msg/GameState"),
    ];
    let mut ids = BTreeMap::new();
    let mut plans = BTreeMap::new();
    for (topic, ty) in streams {
        let schema = w.add_schema(ty, "ros2msg", lib.schema_text(ty)?.as_bytes())?;
        ids.insert(
            topic,
            w.add_channel(schema, topic, "cdr", &BTreeMap::new())?,
        );
        plans.insert(topic, DecodePlan::compile(&lib.registry, ty)?);
    }
    let mut seq: BTreeMap<u16, u32> = BTreeMap::new();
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
    let mut written = 0u64;
    let mut emit =
        |w: &mut mcap::Writer<_>, topic: &str, t: i64, v: &Value<'_>| -> Result<(), ExportError> {
            let id = ids[topic];
            let s = seq.entry(id).or_insert(0);
            *s += 1;
            let t = t.max(0) as u64;
            let data = plans[topic].encode(v)?;
            w.write_to_known_channel(
                &mcap::records::MessageHeader {
                    channel_id: id,
                    sequence: *s,
                    log_time: t,
                    publish_time: t,
                },
                &data,
            )?;
            written += 1;
            Ok(())
        };
    for (t, kind, i) in events {
        if kind == 1 {
            let jpeg = match dataset.format() {
                Format::Parquet => dataset.frame_bytes(r, i as u32)?.to_vec(),
                Format::Sqlite => encode_jpeg(&dataset.frame_rgb(r, i as u32)?, 90)
                    .map_err(|e| ExportError::Other(e.to_string()))?,
            };
            let v = Value::Struct(vec![
                ("header", header(t.max(0) as u64, "camera_optical_frame")),
                (
                    "format",
                    Value::String(Cow::Borrowed("rgb8; jpeg compressed rgb8")),
                ),
                ("data", Value::Bytes(&jpeg)),
            ]);
            emit(&mut w, "/camera/image_proc/compressed", t, &v)?;
            continue;
        }
        let tk = &rec.ticks;
        let js = Value::Struct(vec![
            ("header", header(t.max(0) as u64, "")),
            ("name", joint_names(0..JOINTS)),
            ("position", floats(tk.joint_state[i])),
        ]);
        emit(&mut w, "/joint_states", t, &js)?;
        let cmd = Value::Struct(vec![
            ("header", header(t.max(0) as u64, "")),
            ("joint_names", joint_names(0..JOINTS)),
            ("positions", floats(tk.joint_command[i])),
        ]);
        emit(&mut w, "/DynamixelController/command", t, &cmd)?;
        let q = tk.orientation[i];
        let imu = Value::Struct(vec![
            ("header", header(t.max(0) as u64, "imu_frame")),
            ("orientation", quaternion(q)),
        ]);
        emit(&mut w, "/imu/data", t, &imu)?;
        let g = tk.game_state[i];
        if last_game != Some(g) {
            let v = Value::Struct(vec![
                ("header", header(t.max(0) as u64, "")),
                ("game_state", Value::UInt(game_state_code(g))),
            ]);
            emit(&mut w, "/gamestate", t, &v)?;
            last_game = Some(g);
        }
    }
    finish(w, &tmp, out)?;
    Ok(written)
}
