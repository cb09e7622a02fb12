//! `record`: a ROS 2 bag recorded without ROS, as `ros2 bag record` does: every topic on
//! offer (or the named ones) subscribed as it appears, each message written as the CDR bytes
//! it arrived as into an MCAP with `ros2msg` schemas and the writers' QoS in the channel
//! metadata; latched topics read transient local, so their last message is kept even when it
//! was sent before the recorder joined. The file appears only when complete (Ctrl-C or the
//! duration ends it cleanly); `import` and any MCAP reader take it.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use super::dds::{Delivery, Domain, Published, Reader};
use super::Ros2Error;
use crate::bag::{BagWriter, MsgLibrary, TopicId, WriterOptions};

#[derive(Debug, Clone, Default)]
pub struct RecordOptions {
    pub domain_id: u16,
    /// Only these topics (every topic on offer when empty).
    pub topics: Vec<String>,
    /// Stop after this many seconds (until `stop` otherwise).
    pub duration: Option<f64>,
    pub msg_paths: Vec<PathBuf>,
}

#[derive(Debug, Clone, serde::Serialize)]
pub struct RecordReport {
    pub path: PathBuf,
    pub messages: u64,
    /// Messages per topic.
    pub topics: BTreeMap<String, u64>,
    /// Topics on offer that were not recorded, and why (a type with no known definition).
    pub skipped: BTreeMap<String, String>,
    /// Seconds from the first message to the last.
    pub seconds: f64,
    pub bytes: u64,
}

impl std::fmt::Display for RecordReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{}: {} messages on {} topics over {:.2} s, {} bytes",
            self.path.display(),
            self.messages,
            self.topics.len(),
            self.seconds,
            self.bytes
        )?;
        for (topic, n) in &self.topics {
            write!(f, "\n  {topic}: {n}")?;
        }
        for (topic, why) in &self.skipped {
            write!(f, "\n  {topic}: not recorded: {why}")?;
        }
        Ok(())
    }
}

/// How often the domain is asked for new topics.
const DISCOVERY: Duration = Duration::from_millis(200);

/// Records to `out` until the duration has passed or `stop` is set; `progress` is told the
/// messages written so far, about ten times a second.
pub fn record(
    out: &Path,
    opts: &RecordOptions,
    stop: &AtomicBool,
    mut progress: impl FnMut(u64),
) -> Result<RecordReport, Ros2Error> {
    if let Some(d) = opts.duration.filter(|d| !(*d > 0.0 && d.is_finite())) {
        return Err(Ros2Error::Usage(format!(
            "--duration {d} is not a positive time"
        )));
    }
    let lib = MsgLibrary::with_paths(&opts.msg_paths);
    let domain = Domain::join(opts.domain_id, "soccerdata_record")?;
    let mut bag = BagWriter::create(out, &WriterOptions::new("soccerdata record"))?;
    let mut readers: Vec<(Reader, TopicId)> = Vec::new();
    let mut known: BTreeMap<String, String> = BTreeMap::new();
    let mut skipped = BTreeMap::new();
    let (mut first, mut last) = (None::<u64>, 0u64);
    let mut messages = 0u64;
    let began = Instant::now();
    let until = opts.duration.map(|s| began + Duration::from_secs_f64(s));
    let mut discovered_at = None::<Instant>;
    let mut told = Instant::now();
    loop {
        if discovered_at.is_none_or(|t| t.elapsed() >= DISCOVERY) {
            for p in domain.published() {
                let wanted = opts.topics.is_empty() || opts.topics.contains(&p.topic);
                if !wanted || known.contains_key(&p.topic) || skipped.contains_key(&p.topic) {
                    continue;
                }
                if let Some(why) = unknown_type(&lib, &p) {
                    tracing::warn!("{}: not recorded: {why}", p.topic);
                    skipped.insert(p.topic.clone(), why);
                    continue;
                }
                let id = bag.add_topic(&lib, &p.topic, &p.type_name, &qos_metadata(&p))?;
                let delivery = match (p.latched, p.reliable) {
                    (true, _) => Delivery::Latched { depth: 100 },
                    (false, true) => Delivery::Reliable { depth: 1000 },
                    (false, false) => Delivery::Sensor { depth: 1000 },
                };
                readers.push((domain.reader(&p.topic, &p.type_name, delivery)?, id));
                tracing::info!("recording {} ({})", p.topic, p.type_name);
                known.insert(p.topic.clone(), p.type_name.clone());
            }
            discovered_at = Some(Instant::now());
        }
        let mut got = false;
        for (reader, id) in &readers {
            while let Some(m) = reader.take()? {
                let t = now_ns();
                first.get_or_insert(t);
                last = last.max(t);
                bag.write_cdr(*id, t, t, &m.cdr.0)?;
                messages += 1;
                got = true;
            }
        }
        if told.elapsed() >= Duration::from_millis(100) {
            progress(messages);
            told = Instant::now();
        }
        if stop.load(Ordering::Relaxed) || until.is_some_and(|u| Instant::now() >= u) {
            break;
        }
        if !got {
            std::thread::sleep(Duration::from_millis(1));
        }
    }
    progress(messages);
    let topics = bag.counts();
    let bytes = bag.finish()?;
    Ok(RecordReport {
        path: out.to_path_buf(),
        messages,
        topics,
        skipped,
        seconds: first.map_or(0.0, |f| (last - f) as f64 / 1e9),
        bytes,
    })
}

/// Why a topic's type cannot be written with its definition, if it cannot.
fn unknown_type(lib: &MsgLibrary, p: &Published) -> Option<String> {
    lib.schema_text(&p.type_name).err().map(|e| {
        format!(
            "no message definition for {} ({e}); add its .msg files with --msg-path",
            p.type_name
        )
    })
}

/// The channel metadata `ros2 bag record` (Jazzy) writes: the offered QoS profile, from
/// which readers (ours, rosbag2's) tell a latched topic.
fn qos_metadata(p: &Published) -> BTreeMap<String, String> {
    let profile = format!(
        "- history: keep_last\n  depth: {}\n  reliability: {}\n  durability: {}\n  \
         deadline:\n    sec: 9223372036\n    nsec: 854775807\n  \
         lifespan:\n    sec: 9223372036\n    nsec: 854775807\n  \
         liveliness: automatic\n  \
         liveliness_lease_duration:\n    sec: 9223372036\n    nsec: 854775807\n  \
         avoid_ros_namespace_conventions: false\n",
        if p.latched { 1 } else { 10 },
        if p.reliable {
            "reliable"
        } else {
            "best_effort"
        },
        if p.latched {
            "transient_local"
        } else {
            "volatile"
        },
    );
    BTreeMap::from([("offered_qos_profiles".to_string(), profile)])
}

fn now_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn latched_topics_say_so_in_their_metadata() {
        let p = |latched| Published {
            topic: "/gamestate".into(),
            type_name: "game_controller_hl_interfaces/msg/GameState".into(),
            reliable: true,
            latched,
        };
        let text = |latched| qos_metadata(&p(latched))["offered_qos_profiles"].clone();
        assert!(crate::bag::latched(&text(true)));
        assert!(!crate::bag::latched(&text(false)));
    }
}
