//! Pass one over a bag: every synchronized sample pulled through projections (no value
//! trees), timed by the profile's time source and assigned to a segment of the recording.
//! Images are only timed here; their pixels are read in a second pass, for the frames kept.

use std::collections::BTreeMap;

use super::profile::{ImportProfile, ImuSourceRule, TimeSource};
use super::{ImportError, ImportOptions};
use std::path::Path;

use crate::bag::{Bag, Extracted, Filter, Flow, Message, Projection, Topic};
use crate::joints::{CANONICAL_JOINTS, JOINT_COUNT};
use crate::orientation as imu;
use crate::recording::GameState;
use crate::resample::{Admit, Timeline};

use super::build::{Resampler, Sealed};

/// The fields pass one pulls from each synchronized message type.
pub const JOINT_STATE_FIELDS: &[&str] = &["name", "position"];
pub const JOINT_COMMAND_FIELDS: &[&str] = &["joint_names", "positions"];
pub const IMU_FIELDS: &[&str] = &[
    "orientation.x",
    "orientation.y",
    "orientation.z",
    "orientation.w",
];
/// `tf2_msgs/TFMessage`: frames and rotation of every transform.
pub const TF_FIELDS: &[&str] = &[
    "transforms.header.frame_id",
    "transforms.child_frame_id",
    "transforms.transform.rotation.x",
    "transforms.transform.rotation.y",
    "transforms.transform.rotation.z",
    "transforms.transform.rotation.w",
];

/// One sample of a stream, with its segment.
#[derive(Debug, Clone, Copy)]
pub struct Sample<T> {
    pub t: i64,
    pub segment: usize,
    pub value: T,
}

/// A joint-state message: the joints it names, by canonical index.
#[derive(Debug, Clone, Copy)]
pub struct JointSet {
    pub values: [f64; JOINT_COUNT],
    /// Bit j set when joint j was in the message.
    pub present: u32,
}

#[derive(Debug, Clone, Copy)]
pub struct Orientation {
    pub q: imu::Quat,
    pub roll: f64,
    pub pitch: f64,
}

/// The samples pass one read and has not handed on yet, per stream in file order, and what
/// it noticed on the way.
#[derive(Debug, Default)]
pub struct Streams {
    pub joint_states: Vec<Sample<JointSet>>,
    pub joint_commands: Vec<Sample<JointSet>>,
    pub orientation: Vec<Sample<Orientation>>,
    /// The value is the frame's ordinal among the image topic's messages.
    pub images: Vec<Sample<u64>>,
    pub game_state: Vec<Sample<GameState>>,
    pub timeline: Option<Timeline>,
    pub topics: BTreeMap<String, String>,
    pub imu_source: String,
    pub image_topic: Option<String>,
    pub image_type: Option<String>,
    pub camera_size: Option<(u32, u32)>,
    pub team_color: Option<i64>,
    pub dropped: BTreeMap<String, u64>,
    pub warnings: Vec<String>,
}

impl Streams {
    fn drop_one(&mut self, why: &str) {
        *self.dropped.entry(why.to_string()).or_insert(0) += 1;
    }
}

/// Which topic of the profile's list is on offer (the first decodable one with messages).
fn pick<'b>(available: &'b [Topic], candidates: &[String]) -> Option<&'b Topic> {
    candidates
        .iter()
        .filter_map(|c| available.iter().find(|t| t.name == *c))
        .find(|t| t.decoder.is_ok() && t.count > 0)
}

fn require<'b>(
    source: &Path,
    available: &'b [Topic],
    what: &str,
    candidates: &[String],
) -> Result<&'b Topic, ImportError> {
    pick(available, candidates).ok_or_else(|| ImportError::MissingTopic {
        path: source.to_path_buf(),
        what: what.to_string(),
        candidates: candidates.to_vec(),
    })
}

/// A projection plus where its header stamp is, when the time source needs it.
struct Reader {
    projection: Projection,
    out: Extracted,
    /// Slots of `header.stamp.sec` and `.nanosec`, when selected.
    stamp: Option<(usize, usize)>,
}

impl Reader {
    fn new(topic: &Topic, fields: &[&str], time: TimeSource) -> Result<Self, ImportError> {
        let plan = topic.decoder.as_ref().map_err(|e| ImportError::Schema {
            topic: topic.name.clone(),
            reason: e.clone(),
        })?;
        let mut all: Vec<&str> = fields.to_vec();
        let stamp = if time == TimeSource::HeaderStamp
            && !fields.iter().any(|f| f.starts_with("transforms."))
        {
            all.extend(["header.stamp.sec", "header.stamp.nanosec"]);
            Some((fields.len(), fields.len() + 1))
        } else {
            None
        };
        let projection = Projection::new(plan, &all).map_err(|e| ImportError::Schema {
            topic: topic.name.clone(),
            reason: e.to_string(),
        })?;
        let out = projection.output();
        Ok(Reader {
            projection,
            out,
            stamp,
        })
    }

    fn read(&mut self, m: &Message<'_>) -> Result<(), ImportError> {
        self.projection
            .extract(m.data, &mut self.out)
            .map_err(|e| ImportError::Bag(m.error(e)))
    }

    /// The message's time by the profile's source (after `read`).
    fn time(&self, m: &Message<'_>, source: TimeSource) -> i64 {
        match (source, self.stamp) {
            (TimeSource::LogTime, _) => m.log_time as i64,
            (TimeSource::HeaderStamp, Some((s, n))) => {
                let sec = self.out.ints(s).first().copied().unwrap_or(0);
                let nsec = self.out.ints(n).first().copied().unwrap_or(0);
                sec * 1_000_000_000 + nsec
            }
            _ => m.publish_time as i64,
        }
    }
}

/// Maps a message's joint names to canonical indexes, remembering the last list (robots send
/// the same names in every message).
#[derive(Default)]
struct NameCache {
    names: Vec<Vec<u8>>,
    index: Vec<Option<usize>>,
}

impl NameCache {
    fn map<'a>(
        &mut self,
        profile: &ImportProfile,
        names: impl Iterator<Item = &'a [u8]>,
        unknown: &mut Vec<String>,
    ) -> &[Option<usize>] {
        let names: Vec<&[u8]> = names.collect();
        let same = names.len() == self.names.len()
            && names
                .iter()
                .zip(&self.names)
                .all(|(a, b)| *a == b.as_slice());
        if !same {
            self.names = names.iter().map(|n| n.to_vec()).collect();
            self.index = names
                .iter()
                .map(|n| {
                    let s = String::from_utf8_lossy(n);
                    let i = profile.joint_index(&s);
                    if i.is_none() && !unknown.contains(&s.to_string()) {
                        unknown.push(s.to_string());
                    }
                    i
                })
                .collect();
        }
        &self.index
    }
}

fn joint_set(index: &[Option<usize>], values: &[f64]) -> JointSet {
    let mut set = JointSet {
        values: [0.0; JOINT_COUNT],
        present: 0,
    };
    for (i, v) in index.iter().zip(values) {
        if let Some(j) = i {
            set.values[*j] = *v;
            set.present |= 1 << j;
        }
    }
    set
}

/// Pass one: reads every synchronized topic of `bag` as `profile` says, resampling as it
/// goes, and calling `progress(messages read so far)` every 1024 messages; the first
/// segment's kept frames are told to `first_frames` as they settle ([`Resampler::new`]).
pub fn read_streams(
    bag: &Bag,
    profile: &ImportProfile,
    options: &ImportOptions,
    progress: &mut dyn FnMut(u64),
    first_frames: Option<std::sync::mpsc::Sender<u64>>,
) -> Result<(Streams, Resampler), ImportError> {
    let topics = Topics::choose(bag.path(), bag.topics(), profile, options)?;
    let mut pass = PassOne::new(topics, profile, options)?;
    let mut names: Vec<String> = pass.c.topics.values().cloned().collect();
    names.dedup();
    let mut read = 0u64;
    let spool = options.tick_spool.clone();
    let mut resampler = Resampler::new(spool, crate::store::TickSpool::BLOCK, first_frames);
    bag.read(
        &Filter {
            topics: Some(names),
            ..Filter::default()
        },
        |m| -> Result<Flow, ImportError> {
            read += 1;
            if read.is_multiple_of(1024) {
                progress(read);
                resampler.take(pass.sealed())?;
            }
            pass.visit(&m)?;
            Ok(Flow::Continue)
        },
    )?;
    let (streams, rest) = pass.finish();
    resampler.take(rest)?;
    Ok((streams, resampler))
}

/// The topics pass one reads, by role.
pub(super) struct Topics<'b> {
    joint_states: &'b Topic,
    joint_commands: &'b Topic,
    imu: Option<&'b Topic>,
    /// Only when there is no IMU topic: orientation then comes from `/tf`.
    tf: Option<&'b Topic>,
    pub(super) images: Option<&'b Topic>,
    game_state: Option<&'b Topic>,
}

impl<'b> Topics<'b> {
    /// Picks each role's topic from the profile's candidates among `available` (a bag's
    /// topics, or those a live node found published); fails, naming `source`, when a
    /// required one is missing.
    pub(super) fn choose(
        source: &Path,
        available: &'b [Topic],
        profile: &ImportProfile,
        options: &ImportOptions,
    ) -> Result<Self, ImportError> {
        let joint_states = require(
            source,
            available,
            "joint states",
            &profile.topics.joint_states,
        )?;
        let joint_commands = require(
            source,
            available,
            "joint commands",
            &profile.topics.joint_commands,
        )?;
        let imu = match profile.imu.source {
            ImuSourceRule::Tf => None,
            ImuSourceRule::Imu => Some(require(source, available, "IMU", &profile.topics.imu)?),
            ImuSourceRule::Auto => pick(available, &profile.topics.imu),
        };
        let tf = match imu {
            Some(_) => None,
            None => Some(pick(available, &profile.topics.tf).ok_or_else(|| {
                ImportError::MissingTopic {
                    path: source.to_path_buf(),
                    what: "IMU or tf".into(),
                    candidates: [profile.topics.imu.clone(), profile.topics.tf.clone()].concat(),
                }
            })?),
        };
        let images = if options.images {
            pick(available, &profile.topics.images)
        } else {
            None
        };
        let game_state = pick(available, &profile.topics.game_state);
        Ok(Topics {
            joint_states,
            joint_commands,
            imu,
            tf,
            images,
            game_state,
        })
    }

    /// Each role with its topic, under the names [`Streams::topics`] uses.
    fn roles(&self) -> [(&'static str, Option<&'b Topic>); 6] {
        [
            ("joint_states", Some(self.joint_states)),
            ("joint_commands", Some(self.joint_commands)),
            ("imu", self.imu),
            ("tf", self.tf),
            ("images", self.images),
            ("game_state", self.game_state),
        ]
    }
}

/// True when `topic` is the bag topic named `name`.
fn is_topic(topic: Option<&Topic>, name: &str) -> bool {
    topic.is_some_and(|t| t.name == name)
}

/// A joint stream (states or commands): both are name and value lists, read the same way.
struct JointStream {
    reader: Reader,
    names: NameCache,
    /// Why a sample is dropped when it arrives too late for the timeline.
    late: &'static str,
    samples: Vec<Sample<JointSet>>,
}

impl JointStream {
    fn new(
        topic: &Topic,
        fields: &[&str],
        time: TimeSource,
        late: &'static str,
    ) -> Result<Self, ImportError> {
        Ok(JointStream {
            reader: Reader::new(topic, fields, time)?,
            names: NameCache::default(),
            late,
            samples: Vec::new(),
        })
    }
}

/// Pass one's state: a reader per stream, the shared timeline, and what was collected.
pub(super) struct PassOne<'b, 'p> {
    profile: &'p ImportProfile,
    time: TimeSource,
    pub(super) topics: Topics<'b>,
    joint_states: JointStream,
    joint_commands: JointStream,
    /// The IMU's or tf's reader, whichever is the orientation source.
    orient: Reader,
    /// `None` when the image topic's times need no fields (compressed, not header-stamped).
    image: Option<Reader>,
    game: Option<Reader>,
    timeline: Timeline,
    /// Joint names the profile does not know, in the order first seen.
    unknown: Vec<String>,
    image_ordinal: u64,
    pub(super) c: Streams,
}

impl<'b, 'p> PassOne<'b, 'p> {
    /// Compiles the projections of every chosen topic.
    pub(super) fn new(
        topics: Topics<'b>,
        profile: &'p ImportProfile,
        options: &ImportOptions,
    ) -> Result<Self, ImportError> {
        let time = profile.time_source;
        let mut c = Streams::default();
        let joint_states = JointStream::new(
            topics.joint_states,
            JOINT_STATE_FIELDS,
            time,
            "late joint state",
        )?;
        let joint_commands = JointStream::new(
            topics.joint_commands,
            JOINT_COMMAND_FIELDS,
            time,
            "late joint command",
        )?;
        let orient = Self::orientation_reader(&topics, profile, &mut c)?;
        let image = match topics.images {
            Some(t) => {
                c.image_topic = Some(t.name.clone());
                c.image_type = Some(t.type_name.clone());
                Self::image_reader(t, time)?
            }
            None => None,
        };
        let game = match topics.game_state {
            Some(t) => Some(Self::game_reader(t, profile)?),
            None => None,
        };
        for (role, t) in topics.roles() {
            if let Some(t) = t {
                c.topics.insert(role.to_string(), t.name.clone());
            }
        }
        Ok(PassOne {
            profile,
            time,
            topics,
            joint_states,
            joint_commands,
            orient,
            image,
            game,
            timeline: Timeline::new(options.reorder_window_ns, options.split_jump_ns),
            unknown: Vec::new(),
            image_ordinal: 0,
            c,
        })
    }

    /// The IMU's reader, or else tf's (with per-transform stamps when header-stamped);
    /// records which one in `c.imu_source`.
    fn orientation_reader(
        topics: &Topics<'_>,
        profile: &ImportProfile,
        c: &mut Streams,
    ) -> Result<Reader, ImportError> {
        let time = profile.time_source;
        match (topics.imu, topics.tf) {
            (Some(t), _) => {
                c.imu_source = format!("imu {}", t.name);
                Reader::new(t, IMU_FIELDS, time)
            }
            (None, Some(t)) => {
                c.imu_source = format!("tf {} -> {}", profile.imu.tf_parent, profile.imu.tf_child);
                let mut fields = TF_FIELDS.to_vec();
                if time == TimeSource::HeaderStamp {
                    fields.extend([
                        "transforms.header.stamp.sec",
                        "transforms.header.stamp.nanosec",
                    ]);
                }
                Reader::new(t, &fields, time)
            }
            (None, None) => unreachable!("require() found one"),
        }
    }

    /// The camera's size fields (raw images) and stamp; `None` when nothing is needed.
    fn image_reader(t: &Topic, time: TimeSource) -> Result<Option<Reader>, ImportError> {
        let fields: &[&str] = if t.type_name.ends_with("CompressedImage") {
            &[]
        } else {
            &["width", "height"]
        };
        if fields.is_empty() && time != TimeSource::HeaderStamp {
            Ok(None)
        } else {
            Ok(Some(Reader::new(t, fields, time)?))
        }
    }

    /// The profile's state (and penalty) fields, with `team_color` when the type has it.
    fn game_reader(t: &Topic, profile: &ImportProfile) -> Result<Reader, ImportError> {
        let time = profile.time_source;
        let mut fields = vec![profile.game_state.field.as_str()];
        if let Some(p) = &profile.game_state.penalized_field {
            fields.push(p);
        }
        let with_color: Vec<&str> = fields.iter().copied().chain(["team_color"]).collect();
        Reader::new(t, &with_color, time).or_else(|_| Reader::new(t, &fields, time))
    }

    /// Hands one message to its stream.
    pub(super) fn visit(&mut self, m: &Message<'_>) -> Result<(), ImportError> {
        let name = m.topic.name.as_str();
        if name == self.topics.joint_states.name {
            self.joints(m, false)
        } else if name == self.topics.joint_commands.name {
            self.joints(m, true)
        } else if is_topic(self.topics.imu, name) {
            self.imu(m)
        } else if is_topic(self.topics.tf, name) {
            self.tf(m)
        } else if is_topic(self.topics.images, name) {
            self.image(m)
        } else if is_topic(self.topics.game_state, name) {
            self.game_state(m)
        } else {
            Ok(())
        }
    }

    /// A joint-state (or, with `commands`, joint-command) message.
    fn joints(&mut self, m: &Message<'_>, commands: bool) -> Result<(), ImportError> {
        let s = if commands {
            &mut self.joint_commands
        } else {
            &mut self.joint_states
        };
        s.reader.read(m)?;
        let t = s.reader.time(m, self.time);
        let Admit::Keep(segment) = self.timeline.admit(t, true) else {
            self.c.drop_one(s.late);
            return Ok(());
        };
        let index = s.names.map(
            self.profile,
            s.reader.out.texts(0, m.data),
            &mut self.unknown,
        );
        let value = joint_set(index, s.reader.out.floats(1));
        s.samples.push(Sample { t, segment, value });
        Ok(())
    }

    fn imu(&mut self, m: &Message<'_>) -> Result<(), ImportError> {
        let orient = &mut self.orient;
        orient.read(m)?;
        let t = orient.time(m, self.time);
        let Admit::Keep(segment) = self.timeline.admit(t, true) else {
            self.c.drop_one("late IMU");
            return Ok(());
        };
        let f = |i: usize| orient.out.floats(i).first().copied().unwrap_or(0.0);
        let (q, roll, pitch) = imu::yaw_free([f(0), f(1), f(2), f(3)]);
        self.c.orientation.push(Sample {
            t,
            segment,
            value: Orientation { q, roll, pitch },
        });
        Ok(())
    }

    /// A tf message: the profile's parent -> child transform, in either direction, per
    /// transform of the message.
    fn tf(&mut self, m: &Message<'_>) -> Result<(), ImportError> {
        let (parent, child) = (
            self.profile.imu.tf_parent.as_bytes(),
            self.profile.imu.tf_child.as_bytes(),
        );
        let orient = &mut self.orient;
        orient.read(m)?;
        let frames: Vec<&[u8]> = orient.out.texts(0, m.data).collect();
        let children: Vec<&[u8]> = orient.out.texts(1, m.data).collect();
        for (i, (f, ch)) in frames.iter().zip(&children).enumerate() {
            let q = [
                orient.out.floats(2)[i],
                orient.out.floats(3)[i],
                orient.out.floats(4)[i],
                orient.out.floats(5)[i],
            ];
            // The transform as named, or its inverse if recorded the other way round.
            let q = if *f == parent && *ch == child {
                q
            } else if *f == child && *ch == parent {
                imu::conjugate(q)
            } else {
                continue;
            };
            let t = if self.time == TimeSource::HeaderStamp {
                orient.out.ints(6)[i] * 1_000_000_000 + orient.out.ints(7)[i]
            } else {
                orient.time(m, self.time)
            };
            let Admit::Keep(segment) = self.timeline.admit(t, true) else {
                self.c.drop_one("late tf");
                return Ok(());
            };
            let (q, roll, pitch) = imu::from_footprint_transform(q);
            self.c.orientation.push(Sample {
                t,
                segment,
                value: Orientation { q, roll, pitch },
            });
        }
        Ok(())
    }

    /// A camera frame: only its time, ordinal and (once) the camera size.
    fn image(&mut self, m: &Message<'_>) -> Result<(), ImportError> {
        let ordinal = self.image_ordinal;
        self.image_ordinal += 1;
        let t = match self.image.as_mut() {
            Some(r) => {
                r.read(m)?;
                if self.c.camera_size.is_none() && r.out.ints(0).len() == 1 {
                    self.c.camera_size = Some((r.out.ints(0)[0] as u32, r.out.ints(1)[0] as u32));
                }
                r.time(m, self.time)
            }
            None => match self.time {
                TimeSource::LogTime => m.log_time as i64,
                _ => m.publish_time as i64,
            },
        };
        let Admit::Keep(segment) = self.timeline.admit(t, false) else {
            self.c.drop_one("late image");
            return Ok(());
        };
        self.c.images.push(Sample {
            t,
            segment,
            value: ordinal,
        });
        Ok(())
    }

    /// A game-controller message, classified by the profile's rule; remembers the team
    /// colour when the message has one.
    fn game_state(&mut self, m: &Message<'_>) -> Result<(), ImportError> {
        let Some(g) = self.game.as_mut() else {
            return Ok(());
        };
        g.read(m)?;
        let t = g.time(m, self.time);
        let Admit::Keep(segment) = self.timeline.admit(t, false) else {
            self.c.drop_one("late game state");
            return Ok(());
        };
        let rule = &self.profile.game_state;
        let state = g.out.ints(0).first().copied().unwrap_or(-1);
        let penalized =
            rule.penalized_field.is_some() && g.out.ints(1).first().is_some_and(|p| *p != 0);
        let value = if penalized || rule.stopped.contains(&state) {
            GameState::Stopped
        } else if rule.playing.contains(&state) {
            GameState::Playing
        } else if rule.positioning.contains(&state) {
            GameState::Positioning
        } else {
            GameState::Unknown
        };
        let color_slot = if rule.penalized_field.is_some() { 2 } else { 1 };
        if let Some(color) = g.out.ints(color_slot).first() {
            self.c.team_color = Some(*color);
        }
        self.c.game_state.push(Sample { t, segment, value });
        Ok(())
    }

    /// Moves the joint samples read so far into `c` (as `finish` does), for a reader that
    /// takes samples as they come.
    pub(super) fn collect_joints(&mut self) {
        self.c.joint_states.append(&mut self.joint_states.samples);
        self.c
            .joint_commands
            .append(&mut self.joint_commands.samples);
    }

    /// Moves out the samples no later message can precede: those of closed segments, and
    /// those older than the reorder window allows a message to be.
    pub(super) fn sealed(&mut self) -> Sealed {
        self.collect_joints();
        let (current, bound) = self.timeline.sealed();
        Sealed::take_from(&mut self.c, current, Some(bound))
    }

    /// What pass one noticed, with a warning naming the joints the profile did not know,
    /// and every sample not yet handed on (the bag has ended: every segment is closed).
    pub(super) fn finish(mut self) -> (Streams, Sealed) {
        self.collect_joints();
        let rest = Sealed::take_from(&mut self.c, self.timeline.segments() - 1, None);
        let mut c = self.c;
        if !self.unknown.is_empty() {
            c.warnings.push(format!(
                "joint names not in profile {}: {} (ignored; canonical: {})",
                self.profile.name,
                self.unknown.join(", "),
                CANONICAL_JOINTS.join(" ")
            ));
        }
        c.timeline = Some(self.timeline);
        (c, rest)
    }
}
