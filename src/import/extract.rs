//! Pass one over a bag: every synchronized sample pulled through projections (no value
//! trees), timed by the profile's time source and assigned to a segment of the recording.
//! Images are only timed here; their pixels are read in a second pass, for the frames kept.

use std::collections::BTreeMap;

use super::profile::{ImportProfile, ImuSourceRule, TimeSource};
use super::{ImportError, ImportOptions};
use crate::bag::{Bag, Extracted, Filter, Flow, Message, Projection};
use crate::joints::{CANONICAL_JOINTS, JOINTS};
use crate::orientation as imu;
use crate::recording::GameState;
use crate::resample::{Admit, Timeline};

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
    pub values: [f64; JOINTS],
    /// Bit j set when joint j was in the message.
    pub present: u32,
}

#[derive(Debug, Clone, Copy)]
pub struct Orientation {
    pub q: imu::Quat,
    pub roll: f64,
    pub pitch: f64,
}

/// Everything pass one collected, in file order per stream.
#[derive(Debug, Default)]
pub struct Collected {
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

impl Collected {
    fn drop_one(&mut self, why: &str) {
        *self.dropped.entry(why.to_string()).or_insert(0) += 1;
    }
}

/// Which topic of the profile's list this bag has (the first decodable one).
fn pick<'b>(bag: &'b Bag, candidates: &[String]) -> Option<&'b crate::bag::Topic> {
    candidates
        .iter()
        .filter_map(|c| bag.topic(c))
        .find(|t| t.decoder.is_ok() && t.count > 0)
}

fn require<'b>(
    bag: &'b Bag,
    what: &str,
    candidates: &[String],
) -> Result<&'b crate::bag::Topic, ImportError> {
    pick(bag, candidates).ok_or_else(|| ImportError::MissingTopic {
        path: bag.path().to_path_buf(),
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
    fn new(
        topic: &crate::bag::Topic,
        fields: &[&str],
        time: TimeSource,
    ) -> Result<Self, ImportError> {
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
        values: [0.0; JOINTS],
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

/// Pass one: reads every synchronized topic of `bag` as `profile` says.
pub fn collect(
    bag: &Bag,
    profile: &ImportProfile,
    options: &ImportOptions,
) -> Result<Collected, ImportError> {
    collect_with_progress(bag, profile, options, &mut |_| {})
}

/// [`collect`], calling `progress(messages read so far)` every 1024 messages.
pub fn collect_with_progress(
    bag: &Bag,
    profile: &ImportProfile,
    options: &ImportOptions,
    progress: &mut dyn FnMut(u64),
) -> Result<Collected, ImportError> {
    let mut read = 0u64;
    let time = profile.time_source;
    let mut c = Collected::default();
    let js_topic = require(bag, "joint states", &profile.topics.joint_states)?;
    let cmd_topic = require(bag, "joint commands", &profile.topics.joint_commands)?;
    let imu_topic = match profile.imu.source {
        ImuSourceRule::Tf => None,
        ImuSourceRule::Imu => Some(require(bag, "IMU", &profile.topics.imu)?),
        ImuSourceRule::Auto => pick(bag, &profile.topics.imu),
    };
    let tf_topic = match imu_topic {
        Some(_) => None,
        None => Some(
            pick(bag, &profile.topics.tf).ok_or_else(|| ImportError::MissingTopic {
                path: bag.path().to_path_buf(),
                what: "IMU or tf".into(),
                candidates: [profile.topics.imu.clone(), profile.topics.tf.clone()].concat(),
            })?,
        ),
    };
    let image_topic = if options.images {
        pick(bag, &profile.topics.images)
    } else {
        None
    };
    let game_topic = pick(bag, &profile.topics.game_state);

    let mut js = Reader::new(js_topic, JOINT_STATE_FIELDS, time)?;
    let mut cmd = Reader::new(cmd_topic, JOINT_COMMAND_FIELDS, time)?;
    let mut orient = match (imu_topic, tf_topic) {
        (Some(t), _) => {
            c.imu_source = format!("imu {}", t.name);
            Reader::new(t, IMU_FIELDS, time)?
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
            Reader::new(t, &fields, time)?
        }
        (None, None) => unreachable!("require() found one"),
    };
    let mut image = match image_topic {
        Some(t) => {
            let fields: &[&str] = if t.type_name.ends_with("CompressedImage") {
                &[]
            } else {
                &["width", "height"]
            };
            let r = if fields.is_empty() && time != TimeSource::HeaderStamp {
                None
            } else {
                Some(Reader::new(t, fields, time)?)
            };
            c.image_topic = Some(t.name.clone());
            c.image_type = Some(t.type_name.clone());
            Some(r)
        }
        None => None,
    };
    let mut game = match game_topic {
        Some(t) => {
            let mut fields = vec![profile.game_state.field.as_str()];
            if let Some(p) = &profile.game_state.penalized_field {
                fields.push(p);
            }
            let with_color: Vec<&str> = fields.iter().copied().chain(["team_color"]).collect();
            Some(Reader::new(t, &with_color, time).or_else(|_| Reader::new(t, &fields, time))?)
        }
        None => None,
    };
    for (role, t) in [
        ("joint_states", Some(js_topic)),
        ("joint_commands", Some(cmd_topic)),
        ("imu", imu_topic),
        ("tf", tf_topic),
        ("images", image_topic),
        ("game_state", game_topic),
    ] {
        if let Some(t) = t {
            c.topics.insert(role.to_string(), t.name.clone());
        }
    }

    let mut topics: Vec<String> = c.topics.values().cloned().collect();
    topics.dedup();
    let mut timeline = Timeline::new(options.reorder_window_ns, options.split_jump_ns);
    let (mut js_names, mut cmd_names) = (NameCache::default(), NameCache::default());
    let mut unknown = Vec::new();
    let mut image_ordinal = 0u64;
    let (parent, child) = (
        profile.imu.tf_parent.as_bytes(),
        profile.imu.tf_child.as_bytes(),
    );
    let mut result = Ok(());
    bag.read(
        &Filter {
            topics: Some(topics),
            ..Filter::default()
        },
        |m| -> Result<Flow, crate::bag::BagError> {
            read += 1;
            if read % 1024 == 0 {
                progress(read);
            }
            let step = (|| -> Result<(), ImportError> {
                let name = m.topic.name.as_str();
                if name == js_topic.name {
                    js.read(&m)?;
                    let t = js.time(&m, time);
                    let Admit::Keep(segment) = timeline.admit(t, true) else {
                        c.drop_one("late joint state");
                        return Ok(());
                    };
                    let index = js_names.map(profile, js.out.texts(0, m.data), &mut unknown);
                    let value = joint_set(index, js.out.floats(1));
                    c.joint_states.push(Sample { t, segment, value });
                } else if name == cmd_topic.name {
                    cmd.read(&m)?;
                    let t = cmd.time(&m, time);
                    let Admit::Keep(segment) = timeline.admit(t, true) else {
                        c.drop_one("late joint command");
                        return Ok(());
                    };
                    let index = cmd_names.map(profile, cmd.out.texts(0, m.data), &mut unknown);
                    let value = joint_set(index, cmd.out.floats(1));
                    c.joint_commands.push(Sample { t, segment, value });
                } else if imu_topic.is_some_and(|t| t.name == name) {
                    orient.read(&m)?;
                    let t = orient.time(&m, time);
                    let Admit::Keep(segment) = timeline.admit(t, true) else {
                        c.drop_one("late IMU");
                        return Ok(());
                    };
                    let f = |i: usize| orient.out.floats(i).first().copied().unwrap_or(0.0);
                    let (q, roll, pitch) = imu::yaw_free([f(0), f(1), f(2), f(3)]);
                    c.orientation.push(Sample {
                        t,
                        segment,
                        value: Orientation { q, roll, pitch },
                    });
                } else if tf_topic.is_some_and(|t| t.name == name) {
                    orient.read(&m)?;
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
                        let t = if time == TimeSource::HeaderStamp {
                            orient.out.ints(6)[i] * 1_000_000_000 + orient.out.ints(7)[i]
                        } else {
                            orient.time(&m, time)
                        };
                        let Admit::Keep(segment) = timeline.admit(t, true) else {
                            c.drop_one("late tf");
                            return Ok(());
                        };
                        let (q, roll, pitch) = imu::from_footprint_transform(q);
                        c.orientation.push(Sample {
                            t,
                            segment,
                            value: Orientation { q, roll, pitch },
                        });
                    }
                } else if image_topic.is_some_and(|t| t.name == name) {
                    let ordinal = image_ordinal;
                    image_ordinal += 1;
                    let t = match image.as_mut().and_then(|r| r.as_mut()) {
                        Some(r) => {
                            r.read(&m)?;
                            if c.camera_size.is_none() && r.out.ints(0).len() == 1 {
                                c.camera_size =
                                    Some((r.out.ints(0)[0] as u32, r.out.ints(1)[0] as u32));
                            }
                            r.time(&m, time)
                        }
                        None => match time {
                            TimeSource::LogTime => m.log_time as i64,
                            _ => m.publish_time as i64,
                        },
                    };
                    let Admit::Keep(segment) = timeline.admit(t, false) else {
                        c.drop_one("late image");
                        return Ok(());
                    };
                    c.images.push(Sample {
                        t,
                        segment,
                        value: ordinal,
                    });
                } else if let Some(g) = game
                    .as_mut()
                    .filter(|_| game_topic.is_some_and(|t| t.name == name))
                {
                    g.read(&m)?;
                    let t = g.time(&m, time);
                    let Admit::Keep(segment) = timeline.admit(t, false) else {
                        c.drop_one("late game state");
                        return Ok(());
                    };
                    let state = g.out.ints(0).first().copied().unwrap_or(-1);
                    let penalized = profile.game_state.penalized_field.is_some()
                        && g.out.ints(1).first().is_some_and(|p| *p != 0);
                    let rule = &profile.game_state;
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
                        c.team_color = Some(*color);
                    }
                    c.game_state.push(Sample { t, segment, value });
                }
                Ok(())
            })();
            match step {
                Ok(()) => Ok(Flow::Continue),
                Err(e) => {
                    result = Err(e);
                    Ok(Flow::Stop)
                }
            }
        },
    )?;
    result?;
    if !unknown.is_empty() {
        c.warnings.push(format!(
            "joint names not in profile {}: {} (ignored; canonical: {})",
            profile.name,
            unknown.join(", "),
            CANONICAL_JOINTS.join(" ")
        ));
    }
    c.timeline = Some(timeline);
    Ok(c)
}
