//! Pass one for messages that arrive one at a time (a live ROS 2 node): each message goes
//! through import's own projections and rules (joint names by the profile, IMU or tf, the
//! game controller's states), and each 50 Hz tick takes every stream's last sample at or
//! before it, as import's resampling does over a whole bag. So a robot's live inputs are
//! the inputs the model was trained on.

use std::path::Path;

use super::extract::{Orientation, PassOne, Topics};
use super::{FrameReader, ImportError, ImportOptions, ImportProfile};
use crate::bag::{Message, Topic};
use crate::frame::{FrameEncoding, Rgb, STORED_SIZE};
use crate::joints::{CANONICAL_JOINTS, JOINT_COUNT};
use crate::recording::{GameState, Ticks};

/// Each joint's last value and whether it has one yet.
#[derive(Debug, Clone, Copy, Default)]
struct Held {
    values: [f64; JOINT_COUNT],
    present: u32,
}

impl Held {
    fn missing(&self) -> Vec<&'static str> {
        (0..JOINT_COUNT)
            .filter(|j| self.present & (1 << j) == 0)
            .map(|j| CANONICAL_JOINTS[j])
            .collect()
    }
}

/// What a tick could not be made without: the modalities with no sample yet.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Waiting(pub Vec<String>);

impl std::fmt::Display for Waiting {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "waiting for {}", self.0.join(", "))
    }
}

/// A live node's inputs: messages in, one resampled tick out whenever asked.
pub struct LiveInputs<'a> {
    pass: PassOne<'a, 'a>,
    frames: Option<FrameReader>,
    state: Held,
    command: Held,
    orientation: Option<Orientation>,
    game_state: GameState,
    last_joint_state_ns: Option<i64>,
}

impl<'a> LiveInputs<'a> {
    /// The profile's topics chosen among `available` (the topics found published, each with
    /// its decoder) as import chooses them in a bag; `source` names where they come from in
    /// errors (a DDS domain).
    pub fn new(
        source: &Path,
        available: &'a [Topic],
        profile: &'a ImportProfile,
        options: &ImportOptions,
    ) -> Result<Self, ImportError> {
        let topics = Topics::choose(source, available, profile, options)?;
        let frames = topics.images.map(FrameReader::new).transpose()?;
        Ok(LiveInputs {
            pass: PassOne::new(topics, profile, options)?,
            frames,
            state: Held::default(),
            command: Held::default(),
            orientation: None,
            game_state: GameState::Unknown,
            last_joint_state_ns: None,
        })
    }

    /// The topic chosen for each role (`joint_states`, `imu`, ... as in a recording's
    /// metadata).
    pub fn topics(&self) -> &std::collections::BTreeMap<String, String> {
        &self.pass.c.topics
    }

    /// Takes one message (timed by the profile's time source, from `m`'s times); a camera
    /// frame comes back decoded at the stored size (480 x 480 RGB), with its time.
    pub fn visit(&mut self, m: &Message<'_>) -> Result<Option<(i64, Rgb)>, ImportError> {
        let frames_before = self.pass.c.images.len();
        self.pass.visit(m)?;
        let (Some(reader), Some(sample)) =
            (self.frames.as_mut(), self.pass.c.images.get(frames_before))
        else {
            return Ok(None);
        };
        let t = sample.t;
        self.pass.c.images.clear();
        let frame = reader.read(m)?;
        let (data, _) = FrameEncoding::RawRgb.store(&frame)?;
        let rgb = Rgb {
            width: STORED_SIZE,
            height: STORED_SIZE,
            data,
        };
        Ok(Some((t, rgb)))
    }

    /// For a robot this node alone commands: until a command arrives, the command history
    /// holds the robot's posture (its joint states), as a robot holding still is commanded.
    pub fn command_posture(&mut self) {
        let missing = self.state.present & !self.command.present;
        for j in (0..JOINT_COUNT).filter(|j| missing & (1 << j) != 0) {
            self.command.values[j] = self.state.values[j];
        }
        self.command.present |= missing;
    }

    /// The time of the newest joint state taken into a tick.
    pub fn last_joint_state_ns(&self) -> Option<i64> {
        self.last_joint_state_ns
    }

    /// The tick at `t` (one row): every stream held at its last sample at or before `t`,
    /// joints one by one; what is still missing when a synchronized stream (joint states,
    /// every joint's command, orientation) has no sample yet. Samples up to `t` are consumed.
    pub fn tick(&mut self, t: i64) -> Result<Ticks, Waiting> {
        self.pass.collect_joints();
        let c = &mut self.pass.c;
        for s in c.joint_states.iter().filter(|s| s.t <= t) {
            hold(&mut self.state, &s.value);
            self.last_joint_state_ns = Some(s.t);
        }
        c.joint_states.retain(|s| s.t > t);
        for s in c.joint_commands.iter().filter(|s| s.t <= t) {
            hold(&mut self.command, &s.value);
        }
        c.joint_commands.retain(|s| s.t > t);
        if let Some(s) = c.orientation.iter().rfind(|s| s.t <= t) {
            self.orientation = Some(s.value);
        }
        c.orientation.retain(|s| s.t > t);
        if let Some(s) = c.game_state.iter().rfind(|s| s.t <= t) {
            self.game_state = s.value;
        }
        c.game_state.retain(|s| s.t > t);

        let mut waiting = Vec::new();
        if self.state.present == 0 {
            waiting.push(format!("joint states ({})", c.topics["joint_states"]));
        }
        let missing = self.command.missing();
        if !missing.is_empty() {
            waiting.push(format!(
                "joint commands ({}: {})",
                c.topics["joint_commands"],
                missing.join(" ")
            ));
        }
        let Some(o) = self.orientation.filter(|_| waiting.is_empty()) else {
            if self.orientation.is_none() {
                waiting.push(format!("orientation ({})", c.imu_source));
            }
            return Err(Waiting(waiting));
        };
        Ok(Ticks {
            time_ns: vec![t],
            joint_state: vec![self.state.values],
            joint_command: vec![self.command.values],
            orientation: vec![o.q],
            roll: vec![o.roll],
            pitch: vec![o.pitch],
            game_state: vec![self.game_state],
        })
    }
}

/// The joints a message named take its values; the others keep theirs.
fn hold(held: &mut Held, set: &super::extract::JointSet) {
    for j in 0..JOINT_COUNT {
        if set.present & (1 << j) != 0 {
            held.values[j] = set.values[j];
        }
    }
    held.present |= set.present;
}
