//! A deterministic generator of Hamburg Bit-Bots-shaped ROS 2 bags, written through
//! [`BagWriter`]: the test and benchmark input we control, with knobs for every nastiness a real
//! recorder produces (jitter, reordering, clock jumps, truncation, partial command sets).

mod motion;

use std::borrow::Cow;
use std::collections::BTreeMap;
use std::fmt;
use std::path::PathBuf;

use crate::bag::values::{self, floats, header, joint_names, quaternion};
use crate::bag::{BagWriter, MsgLibrary, TopicId, Value, WriteError, WriterOptions};
use crate::joints::{HEAD_JOINTS, JOINT_COUNT};
use crate::rng::SplitMix;
pub use motion::{
    quaternion_from_roll_pitch, Motion, Task, Variation, ARM_JOINTS, CUE_ARMS_RAD, CUE_LEAD_S,
    CUE_MOVE_S, CUE_PERIOD_S, GESTURE_S, GESTURE_STILL_S, STAND_S, WALK_S,
};

/// Image width and height of the Bit-Bots Basler camera with binning 4.
pub const RAW_WIDTH: u32 = 512;
pub const RAW_HEIGHT: u32 = 384;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ImageKind {
    /// `sensor_msgs/Image`, bgr8 512x384, as the robots record.
    Raw,
    /// `sensor_msgs/CompressedImage` holding JPEG.
    Jpeg,
    None,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CommandLayout {
    /// RoboCup 2024: header, joint_names, positions, velocities, accelerations, max_currents.
    Y2024,
    /// 2025-01: `bool from_hcm` after the header.
    Y2025,
    /// 2026-04: `max_currents` renamed `max_torques`.
    Y2026,
    /// HEAD: `kp` and `kd` added.
    Head,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ChunkCompression {
    None,
    Zstd,
    Lz4,
}

crate::names::named!(
    ImageKind,
    "image kind",
    "raw" => ImageKind::Raw,
    "jpeg" => ImageKind::Jpeg,
    "none" => ImageKind::None,
);

crate::names::named!(
    CommandLayout,
    "command layout",
    "2024" => CommandLayout::Y2024,
    "2025-01" => CommandLayout::Y2025,
    "2026-04" => CommandLayout::Y2026,
    "head" => CommandLayout::Head,
);

crate::names::named!(
    ChunkCompression,
    "chunk compression",
    "none" => ChunkCompression::None,
    "zstd" => ChunkCompression::Zstd,
    "lz4" => ChunkCompression::Lz4,
);

/// Every knob of a generated bag.
#[derive(Debug, Clone)]
pub struct Fixture {
    /// Where to write the `.mcap`.
    pub output: PathBuf,
    /// Recorded seconds.
    pub duration: f64,
    pub joint_rate: f64,
    pub imu_rate: f64,
    /// Rate of body-joint commands (the head's have their own rate when partial).
    pub command_rate: f64,
    pub head_command_rate: f64,
    pub tf_rate: f64,
    pub camera_rate: f64,
    /// The camera's frames this many milliseconds after the other streams' samples.
    pub camera_offset_ms: f64,
    pub gamestate_rate: f64,
    pub images: ImageKind,
    /// Leave `/imu/data` out (orientation then only in `/tf`).
    pub no_imu: bool,
    pub command_layout: CommandLayout,
    /// Command all 20 joints in every message instead of body and head apart.
    pub full_commands: bool,
    /// Command topic name (`/joint_command` on newer robots).
    pub command_topic: String,
    /// publish_time = stamp + uniform(0, jitter) microseconds.
    pub jitter_us: u64,
    /// Fraction of messages written one place late (out of order in the file).
    pub out_of_order: f64,
    /// At this many seconds the clock jumps backwards by `clock_jump_by`.
    pub clock_jump_at: Option<f64>,
    pub clock_jump_by: f64,
    /// Cut the finished file to this many bytes (a crashed recorder).
    pub truncate: Option<u64>,
    pub compression: ChunkCompression,
    /// Write messages outside chunks (no chunk indexes, no compression).
    pub no_chunks: bool,
    /// Uncompressed chunk size in bytes (rosbag2's default is 768 KiB).
    pub chunk_size: u64,
    pub seed: u64,
    /// Seconds of each walking phase of the synthetic robot.
    pub walk_s: f64,
    /// Seconds of each standing-still phase (commands constant).
    pub stand_s: f64,
    /// What the robot does (and the camera shows).
    pub task: Task,
    /// Under `--task gestures`, the probability that a gesture goes up.
    pub gesture_up: f64,
    /// Seeds the task's random draws (cue sides, gesture directions) apart from `--seed`,
    /// which shapes the robot: one robot, other draws.
    pub task_seed: u64,
    /// How the walking differs from the default robot's (rhythm, swing, head, noise).
    pub variation: Variation,
    /// Recording start, seconds since the epoch.
    pub start_sec: u64,
}

impl Fixture {
    /// The defaults, writing to `output`.
    pub fn new(output: impl Into<PathBuf>) -> Self {
        Fixture {
            output: output.into(),
            duration: 10.0,
            joint_rate: 200.0,
            imu_rate: 200.0,
            command_rate: 100.0,
            head_command_rate: 20.0,
            tf_rate: 50.0,
            camera_rate: 10.0,
            camera_offset_ms: 0.0,
            gamestate_rate: 2.0,
            images: ImageKind::Raw,
            no_imu: false,
            command_layout: CommandLayout::Y2024,
            full_commands: false,
            command_topic: "/DynamixelController/command".to_string(),
            jitter_us: 5000,
            out_of_order: 0.0,
            clock_jump_at: None,
            clock_jump_by: 5.0,
            truncate: None,
            compression: ChunkCompression::None,
            no_chunks: false,
            chunk_size: 786_432,
            seed: 1,
            walk_s: motion::WALK_S,
            stand_s: motion::STAND_S,
            task: Task::Walk,
            gesture_up: 0.5,
            task_seed: 0,
            variation: Variation::default(),
            start_sec: 1_721_483_360,
        }
    }

    pub fn start_ns(&self) -> u64 {
        self.start_sec * 1_000_000_000
    }
}

/// What was written.
#[derive(Debug, Clone, serde::Serialize)]
pub struct FixtureReport {
    pub path: PathBuf,
    pub bytes: u64,
    pub messages: BTreeMap<String, u64>,
}

impl fmt::Display for FixtureReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "{}: {} bytes", self.path.display(), self.bytes)?;
        for (t, n) in &self.messages {
            writeln!(f, "  {t}: {n}")?;
        }
        Ok(())
    }
}

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum FixtureError {
    #[error(transparent)]
    Write(#[from] WriteError),
    #[error(transparent)]
    Bag(#[from] crate::bag::BagError),
    #[error("jpeg: {0}")]
    Image(#[from] image::ImageError),
    #[error("duration {0} s: must be positive")]
    Duration(f64),
}

/// The streams of a Bit-Bots recording.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
enum Stream {
    TfStatic,
    JointStates,
    Imu,
    BodyCommand,
    HeadCommand,
    Tf,
    Camera,
    GameState,
}

/// One message to write: which stream, its index there, and its three times.
#[derive(Debug, Clone, Copy)]
struct Event {
    stream: Stream,
    k: u64,
    /// Seconds since start: the nominal sample time that the signals are evaluated at.
    t: f64,
    stamp_ns: u64,
    publish_ns: u64,
    log_ns: u64,
}

/// Writes the bag `args` describes (to a temporary name, renamed when complete).
pub fn write_fixture(args: &Fixture) -> Result<FixtureReport, FixtureError> {
    if !(args.duration > 0.0 && args.duration.is_finite()) {
        return Err(FixtureError::Duration(args.duration));
    }
    let events = schedule(args);
    let lib = MsgLibrary::with_paths(&[]);
    let command_lib = command_library(args, &lib)?;
    let mut writer = BagWriter::create(&args.output, &writer_options(args))?;
    let streams = stream_topics(args, &lib, &command_lib);
    let topics = add_topics(&mut writer, &streams, &events)?;
    write_events(&mut writer, args, &events, &topics)?;
    let messages = writer.counts();
    // A crashed recorder: the finished file cut short.
    let bytes = writer.finish_with(|file| match args.truncate {
        Some(len) => file.set_len(len.min(file.metadata()?.len())),
        None => Ok(()),
    })?;
    Ok(FixtureReport {
        path: args.output.clone(),
        bytes,
        messages,
    })
}

/// Each stream's topic in the writer.
type Topics = BTreeMap<Stream, TopicId>;

const COMMAND_TYPE: &str = "bitbots_msgs/msg/JointCommand";

/// The message library for joint commands: the default, or with the layout's variant of
/// `bitbots_msgs/JointCommand`.
fn command_library(args: &Fixture, lib: &MsgLibrary) -> Result<MsgLibrary, FixtureError> {
    let variant = match args.command_layout {
        CommandLayout::Y2024 => None,
        CommandLayout::Y2025 => Some(include_str!(
            "../../schemas/variants/bitbots_msgs/JointCommand.2025-01.msg"
        )),
        CommandLayout::Y2026 => Some(include_str!(
            "../../schemas/variants/bitbots_msgs/JointCommand.2026-04.msg"
        )),
        CommandLayout::Head => Some(include_str!(
            "../../schemas/variants/bitbots_msgs/JointCommand.head.msg"
        )),
    };
    let mut command_lib = lib.clone();
    if let Some(text) = variant {
        command_lib = MsgLibrary::with_paths(&[]);
        command_lib.replace("bitbots_msgs/JointCommand", text)?;
    }
    Ok(command_lib)
}

/// File, compression and chunking as `args` say.
fn writer_options(args: &Fixture) -> WriterOptions {
    WriterOptions {
        library: "soccerdata-synth".into(),
        compression: match args.compression {
            ChunkCompression::None => None,
            ChunkCompression::Zstd => Some(mcap::Compression::Zstd),
            ChunkCompression::Lz4 => Some(mcap::Compression::Lz4),
        },
        chunk_size: Some(args.chunk_size),
        use_chunks: !args.no_chunks,
    }
}

/// Every stream with a topic of its own: topic, message type and the library defining it
/// (head commands go on the body's topic).
fn stream_topics<'a>(
    args: &'a Fixture,
    lib: &'a MsgLibrary,
    command_lib: &'a MsgLibrary,
) -> Vec<(Stream, &'a str, &'a str, &'a MsgLibrary)> {
    let camera_topic = match args.images {
        ImageKind::Jpeg => "/camera/image_proc/compressed",
        _ => "/camera/image_proc",
    };
    let camera_type = match args.images {
        ImageKind::Jpeg => "sensor_msgs/msg/CompressedImage",
        _ => "sensor_msgs/msg/Image",
    };
    vec![
        (
            Stream::TfStatic,
            "/tf_static",
            "tf2_msgs/msg/TFMessage",
            lib,
        ),
        (
            Stream::JointStates,
            "/joint_states",
            "sensor_msgs/msg/JointState",
            lib,
        ),
        (Stream::Imu, "/imu/data", "sensor_msgs/msg/Imu", lib),
        (
            Stream::BodyCommand,
            &args.command_topic,
            COMMAND_TYPE,
            command_lib,
        ),
        (Stream::Tf, "/tf", "tf2_msgs/msg/TFMessage", lib),
        (Stream::Camera, camera_topic, camera_type, lib),
        (
            Stream::GameState,
            "/gamestate",
            "game_controller_hl_interfaces/msg/GameState",
            lib,
        ),
    ]
}

/// Adds the topic (with rosbag2's QoS metadata) of every stream that has events.
fn add_topics(
    writer: &mut BagWriter,
    streams: &[(Stream, &str, &str, &MsgLibrary)],
    events: &[Event],
) -> Result<Topics, FixtureError> {
    let mut topics = BTreeMap::new();
    for (stream, topic, ty, lib) in streams {
        let used = events.iter().any(|e| {
            e.stream == *stream
                || (*stream == Stream::BodyCommand && e.stream == Stream::HeadCommand)
        });
        if !used {
            continue;
        }
        let durability = if matches!(stream, Stream::TfStatic | Stream::GameState) {
            1
        } else {
            2
        };
        let qos = format!(
            "- history: 3\n  depth: 0\n  reliability: 1\n  durability: {durability}\n  deadline:\n    sec: 9223372036\n    nsec: 854775807\n  lifespan:\n    sec: 9223372036\n    nsec: 854775807\n  liveliness: 1\n  liveliness_lease_duration:\n    sec: 9223372036\n    nsec: 854775807\n  avoid_ros_namespace_conventions: false"
        );
        let meta = BTreeMap::from([("offered_qos_profiles".to_string(), qos)]);
        topics.insert(*stream, writer.add_topic(lib, topic, ty, &meta)?);
    }
    // Head commands share the body's topic (partial joint sets on one topic).
    if let Some(&body) = topics.get(&Stream::BodyCommand) {
        topics.insert(Stream::HeadCommand, body);
    }
    Ok(topics)
}

/// Builds and writes every event's message.
fn write_events(
    writer: &mut BagWriter,
    args: &Fixture,
    events: &[Event],
    topics: &Topics,
) -> Result<(), FixtureError> {
    let motion = Motion::with_phases(args.seed, args.walk_s, args.stand_s)
        .with_task(args.task)
        .with_up_share(args.gesture_up)
        .with_draws(args.task_seed)
        .with_variation(args.variation);
    let mut frame = Vec::new();
    let mut jpeg = Vec::new();
    for e in events {
        let value = event_message(args, &motion, e, &mut frame, &mut jpeg)?;
        writer.write(topics[&e.stream], e.log_ns, e.publish_ns, &value)?;
    }
    Ok(())
}

/// Every message of the recording, in the order the recorder writes them.
fn schedule(args: &Fixture) -> Vec<Event> {
    let mut rng = SplitMix(args.seed ^ 0x5eed);
    let mut events = Vec::new();
    let start = args.start_ns();
    let head_apart = !args.full_commands;
    let mut rates = vec![
        (Stream::JointStates, args.joint_rate),
        (Stream::BodyCommand, args.command_rate),
        (Stream::Tf, args.tf_rate),
        (Stream::GameState, args.gamestate_rate),
    ];
    if !args.no_imu {
        rates.push((Stream::Imu, args.imu_rate));
    }
    if head_apart {
        rates.push((Stream::HeadCommand, args.head_command_rate));
    }
    if args.images != ImageKind::None {
        rates.push((Stream::Camera, args.camera_rate));
    }
    events.push(Event {
        stream: Stream::TfStatic,
        k: 0,
        t: 0.0,
        stamp_ns: start,
        publish_ns: start,
        log_ns: start + 66_000,
    });
    for (stream, rate) in rates {
        if rate.is_nan() || rate <= 0.0 {
            continue;
        }
        let n = (args.duration * rate).floor() as u64;
        let phase = match stream {
            Stream::Camera => (args.camera_offset_ms * 1e6).round().max(0.0) as u64,
            _ => 0,
        };
        for k in 0..n {
            let offset = (k as f64 * 1e9 / rate).round() as u64 + phase;
            let stamp = start + offset;
            let publish = stamp + rng.below(args.jitter_us + 1) * 1000;
            let log = publish + 20_000 + rng.below(250_001);
            events.push(Event {
                stream,
                k,
                t: offset as f64 / 1e9,
                stamp_ns: stamp,
                publish_ns: publish,
                log_ns: log,
            });
        }
    }
    events.sort_by_key(|e| (e.log_ns, e.stream));
    if args.out_of_order > 0.0 {
        let mut i = 1;
        while i + 1 < events.len() {
            if rng.uniform(0.0, 1.0) < args.out_of_order {
                events.swap(i, i + 1);
                i += 2;
            } else {
                i += 1;
            }
        }
    }
    if let Some(at) = args.clock_jump_at {
        let jump = (args.clock_jump_by * 1e9) as u64;
        for e in events.iter_mut().filter(|e| e.t >= at) {
            e.stamp_ns = e.stamp_ns.saturating_sub(jump);
            e.publish_ns = e.publish_ns.saturating_sub(jump);
            e.log_ns = e.log_ns.saturating_sub(jump);
        }
    }
    events
}

fn transform<'a>(stamp: u64, parent: &'a str, child: &'a str, z: f64, q: [f64; 4]) -> Value<'a> {
    Value::Struct(vec![
        ("header", header(stamp, parent)),
        ("child_frame_id", Value::String(Cow::Borrowed(child))),
        (
            "transform",
            Value::Struct(vec![
                (
                    "translation",
                    Value::Struct(vec![
                        ("x", Value::Float(0.0)),
                        ("y", Value::Float(0.0)),
                        ("z", Value::Float(z)),
                    ]),
                ),
                ("rotation", quaternion(q)),
            ]),
        ),
    ])
}

/// The message of one event, as a value of its type.
fn event_message<'a>(
    args: &Fixture,
    motion: &Motion,
    e: &Event,
    frame: &'a mut Vec<u8>,
    jpeg: &'a mut Vec<u8>,
) -> Result<Value<'a>, FixtureError> {
    Ok(match e.stream {
        Stream::TfStatic => tf_static_message(e),
        Stream::JointStates => joint_state_message(motion, e),
        Stream::Imu => imu_message(motion, e),
        Stream::BodyCommand | Stream::HeadCommand => command_message(args, motion, e),
        Stream::Tf => tf_message(motion, e),
        Stream::Camera => camera_message(args, motion, e, frame, jpeg)?,
        Stream::GameState => game_state_message(e),
    })
}

/// `/tf_static`: where the IMU and the camera sit.
fn tf_static_message(e: &Event) -> Value<'static> {
    Value::Struct(vec![(
        "transforms",
        Value::Array(vec![
            transform(
                e.stamp_ns,
                "base_link",
                "imu_frame",
                0.05,
                [0.0, 0.0, 0.0, 1.0],
            ),
            transform(
                e.stamp_ns,
                "head",
                "camera",
                0.04,
                [0.0, 0.05, 0.0, 0.99875],
            ),
        ]),
    )])
}

/// `/joint_states`: every joint's position.
fn joint_state_message(motion: &Motion, e: &Event) -> Value<'static> {
    let t = e.t;
    let all: Vec<usize> = (0..JOINT_COUNT).collect();
    Value::Struct(vec![
        ("header", header(e.stamp_ns, "")),
        ("name", joint_names(all.iter().copied())),
        (
            "position",
            floats((0..JOINT_COUNT).map(|j| motion.state(j, t))),
        ),
        ("velocity", floats((0..JOINT_COUNT).map(|_| 0.0))),
        ("effort", floats((0..JOINT_COUNT).map(|_| 0.0))),
    ])
}

fn imu_message(motion: &Motion, e: &Event) -> Value<'static> {
    let (roll, pitch) = motion.roll_pitch(e.t);
    Value::Struct(vec![
        ("header", header(e.stamp_ns, "imu_frame")),
        (
            "orientation",
            quaternion(quaternion_from_roll_pitch(roll, pitch)),
        ),
        (
            "linear_acceleration",
            Value::Struct(vec![("z", Value::Float(9.81))]),
        ),
    ])
}

/// A joint command: all joints, or the head's or the body's apart. Carries the fields of
/// every layout; the plan encodes those its layout has.
fn command_message(args: &Fixture, motion: &Motion, e: &Event) -> Value<'static> {
    let t = e.t;
    let joints: Vec<usize> = if args.full_commands {
        (0..JOINT_COUNT).collect()
    } else if e.stream == Stream::HeadCommand {
        HEAD_JOINTS.to_vec()
    } else {
        (0..JOINT_COUNT)
            .filter(|j| !HEAD_JOINTS.contains(j))
            .collect()
    };
    let positions: Vec<f64> = joints.iter().map(|&j| motion.command(j, t)).collect();
    values::joint_command(e.stamp_ns, joint_names(joints.iter().copied()), &positions)
}

/// `/tf`: odometry, the torso's orientation (as base_link -> base_footprint) and the neck.
fn tf_message(motion: &Motion, e: &Event) -> Value<'static> {
    let (roll, pitch) = motion.roll_pitch(e.t);
    let q = quaternion_from_roll_pitch(roll, pitch);
    // base_link -> base_footprint is the inverse of the torso's orientation.
    let inv = [-q[0], -q[1], -q[2], q[3]];
    Value::Struct(vec![(
        "transforms",
        Value::Array(vec![
            transform(
                e.stamp_ns,
                "odom",
                "base_footprint",
                0.0,
                [0.0, 0.0, 0.0, 1.0],
            ),
            transform(e.stamp_ns, "base_link", "base_footprint", -0.42, inv),
            transform(e.stamp_ns, "neck", "head", 0.05, [0.0, 0.2955, 0.0, 0.9553]),
        ]),
    )])
}

/// A camera frame, painted into `frame` (and JPEG-encoded into `jpeg` for compressed
/// images); the message borrows whichever buffer it sends.
fn camera_message<'a>(
    args: &Fixture,
    motion: &Motion,
    e: &Event,
    frame: &'a mut Vec<u8>,
    jpeg: &'a mut Vec<u8>,
) -> Result<Value<'a>, FixtureError> {
    match args.task {
        Task::Walk | Task::Gestures => paint_frame(e.k, frame),
        Task::VisualCue => paint_cue(motion.cue_at(e.t).1, frame),
    }
    if args.images == ImageKind::Jpeg {
        jpeg.clear();
        let rgb: Vec<u8> = frame
            .chunks_exact(3)
            .flat_map(|p| [p[2], p[1], p[0]])
            .collect();
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut *jpeg, 85).encode(
            &rgb,
            RAW_WIDTH,
            RAW_HEIGHT,
            image::ExtendedColorType::Rgb8,
        )?;
        Ok(Value::Struct(vec![
            ("header", header(e.stamp_ns, "camera_optical_frame")),
            (
                "format",
                Value::String(Cow::Borrowed("bgr8; jpeg compressed bgr8")),
            ),
            ("data", Value::Bytes(jpeg)),
        ]))
    } else {
        Ok(Value::Struct(vec![
            ("header", header(e.stamp_ns, "camera_optical_frame")),
            ("height", Value::UInt(RAW_HEIGHT as u64)),
            ("width", Value::UInt(RAW_WIDTH as u64)),
            ("encoding", Value::String(Cow::Borrowed("bgr8"))),
            ("is_bigendian", Value::UInt(0)),
            ("step", Value::UInt(RAW_WIDTH as u64 * 3)),
            ("data", Value::Bytes(frame)),
        ]))
    }
}

/// `/gamestate` as game_controller_hl sends it (see [`game_state_at`]).
fn game_state_message(e: &Event) -> Value<'static> {
    let t = e.t;
    let state = game_state_at(t);
    Value::Struct(vec![
        ("header", header(e.stamp_ns, "")),
        ("game_state", Value::UInt(state.0)),
        ("first_half", Value::Bool(true)),
        ("seconds_remaining", Value::Int(600 - t as i64)),
        ("has_kick_off", Value::Bool(true)),
        ("penalized", Value::Bool(state.1)),
        ("team_color", Value::UInt(1)),
        (
            "team_mates_with_penalty",
            Value::Array(vec![Value::Bool(false); 4]),
        ),
        (
            "team_mates_with_red_card",
            Value::Array(vec![Value::Bool(false); 4]),
        ),
    ])
}

/// The Bit-Bots GameState (`game_state`, `penalized`) at `t` seconds: INITIAL, READY, SET,
/// then PLAYING, with a penalty from 20 s to 25 s of every minute.
pub fn game_state_at(t: f64) -> (u64, bool) {
    let state = match t {
        t if t < 1.0 => 0,
        t if t < 3.0 => 1,
        t if t < 4.0 => 2,
        _ => 3,
    };
    let penalized = (20.0..25.0).contains(&(t % 60.0));
    (state, penalized)
}

/// Paints the visual cue (bgr8, 512x384): a dark frame with a bright square in its left or
/// right half.
pub fn paint_cue(left: bool, out: &mut Vec<u8>) {
    let (w, h) = (RAW_WIDTH as usize, RAW_HEIGHT as usize);
    out.clear();
    out.resize(w * h * 3, 30);
    let side = h / 2;
    let x0 = if left { w / 4 } else { 3 * w / 4 } - side / 2;
    for y in (h - side) / 2..(h + side) / 2 {
        out[(y * w + x0) * 3..(y * w + x0 + side) * 3].fill(240);
    }
}

/// Paints frame `k` (bgr8, 512x384): gradients that move, so frames differ and compress.
pub fn paint_frame(k: u64, out: &mut Vec<u8>) {
    let (w, h) = (RAW_WIDTH as usize, RAW_HEIGHT as usize);
    out.resize(w * h * 3, 0);
    let shift = (k * 7) as usize;
    for y in 0..h {
        let row = &mut out[y * w * 3..(y + 1) * w * 3];
        for (x, px) in row.chunks_exact_mut(3).enumerate() {
            px[0] = ((x + shift) & 0xff) as u8;
            px[1] = ((y + shift / 2) & 0xff) as u8;
            px[2] = (((x ^ y) + shift) & 0xff) as u8;
        }
    }
}
