//! Reading ROS 2 recordings: MCAP files, rosbag2 `.db3` files and rosbag2 directories.
//!
//! [`Bag::open`] takes any of the three, works out every topic's type and how to decode it
//! (the schema stored in the file, or `.msg` definitions for `.db3`), and [`Bag::read`] hands
//! the messages out in file order as borrowed [`Message`]s. Channels that cannot be decoded
//! are skipped with a warning naming the topic; the rest of the bag is read.

mod cdr;
mod db3;
mod error;
mod mcap_file;
mod msgdef;
mod msglib;
mod projection;
mod rosbag2;
pub(crate) mod values;
mod writer;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

pub use cdr::{BytesAs, CdrError, DecodePlan, Value};
pub use error::BagError;
pub use mcap_file::{Flow, McapFile, WalkEnd};
pub use msgdef::{
    normalize_type_name, parse_msg, Arity, Field, FieldType, MsgDef, Primitive, Registry,
};
pub use msglib::MsgLibrary;
pub use projection::{Extracted, Projection, Slot};
pub use rosbag2::Metadata;
pub use writer::{BagWriter, TopicId, WriteError, WriterOptions};

/// A channel as its file declares it (MCAP channel + schema, or a `.db3` topics row).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChannelSpec {
    pub topic: String,
    /// The schema name as recorded, e.g. `sensor_msgs/msg/JointState`.
    pub type_name: String,
    pub message_encoding: String,
    /// `ros2msg` for the ROS 2 profile; empty for a `.db3` (definitions come from elsewhere).
    pub schema_encoding: String,
    pub schema: Arc<[u8]>,
    /// Offered with transient-local durability: a late subscriber still gets the last
    /// message, so a few messages say nothing about a rate.
    pub latched: bool,
}

impl ChannelSpec {
    fn from_mcap(ch: &mcap::Channel<'_>) -> Self {
        let schema = ch
            .schema
            .as_ref()
            .map(|s| (&s.name, &s.encoding, &s.data[..]));
        Self::new(&ch.topic, &ch.message_encoding, schema).with_qos(&ch.metadata)
    }

    fn from_records(
        ch: &mcap::records::Channel,
        schema: Option<&(String, String, Vec<u8>)>,
    ) -> Self {
        let schema = schema.map(|(n, e, d)| (n, e, &d[..]));
        Self::new(&ch.topic, &ch.message_encoding, schema).with_qos(&ch.metadata)
    }

    /// rosbag2 stores the offered QoS profiles in a channel's metadata.
    fn with_qos(mut self, metadata: &BTreeMap<String, String>) -> Self {
        self.latched = metadata
            .get("offered_qos_profiles")
            .is_some_and(|q| latched(q));
        self
    }

    /// A channel and its schema (name, encoding, text), if it has one.
    fn new(topic: &str, message_encoding: &str, schema: Option<(&String, &String, &[u8])>) -> Self {
        let (type_name, schema_encoding, schema) = match schema {
            Some((n, e, d)) => (n.clone(), e.clone(), Arc::from(d)),
            None => (String::new(), String::new(), Arc::from(&[][..])),
        };
        ChannelSpec {
            topic: topic.to_string(),
            type_name,
            message_encoding: message_encoding.to_string(),
            schema_encoding,
            schema,
            latched: false,
        }
    }
}

/// Whether rosbag2's offered QoS profiles (YAML text of a list) offer transient-local
/// durability, written `1` up to Iron and `transient_local` from Jazzy on.
pub(crate) fn latched(offered_qos_profiles: &str) -> bool {
    serde_yaml::from_str(offered_qos_profiles).is_ok_and(|v| latched_profiles(&v))
}

/// [`latched`] of profiles already parsed: `metadata.yaml` holds them as YAML text (up to
/// Iron) or as a list (from Jazzy on).
pub(crate) fn latched_profiles(profiles: &serde_yaml::Value) -> bool {
    match profiles {
        serde_yaml::Value::String(text) => latched(text),
        serde_yaml::Value::Sequence(list) => list.iter().any(|p| match p.get("durability") {
            Some(serde_yaml::Value::Number(n)) => n.as_u64() == Some(1),
            Some(serde_yaml::Value::String(s)) => s == "transient_local",
            _ => false,
        }),
        _ => false,
    }
}

/// Which messages a read visits. Times are log times in nanoseconds, both ends inclusive.
#[derive(Debug, Clone, Default)]
pub struct Filter {
    pub topics: Option<Vec<String>>,
    pub start_ns: Option<u64>,
    pub end_ns: Option<u64>,
}

impl Filter {
    pub fn topics<S: Into<String>>(topics: impl IntoIterator<Item = S>) -> Self {
        Filter {
            topics: Some(topics.into_iter().map(Into::into).collect()),
            ..Filter::default()
        }
    }

    fn has_time(&self) -> bool {
        self.start_ns.is_some() || self.end_ns.is_some()
    }

    fn contains_time(&self, t: u64) -> bool {
        self.start_ns.is_none_or(|s| t >= s) && self.end_ns.is_none_or(|e| t <= e)
    }

    fn overlaps(&self, start: u64, end: u64) -> bool {
        self.start_ns.is_none_or(|s| end >= s) && self.end_ns.is_none_or(|e| start <= e)
    }

    fn wants_topic(&self, topic: &str) -> bool {
        self.topics
            .as_ref()
            .is_none_or(|ts| ts.iter().any(|t| t == topic))
    }
}

/// A message as a storage backend yields it: channel id local to its file.
pub struct RawMessage<'a> {
    pub channel: u16,
    pub log_time: u64,
    pub publish_time: u64,
    pub sequence: u32,
    pub data: &'a [u8],
    /// Byte offset of the record (or of its chunk) in the file; the row id for a `.db3`.
    pub offset: u64,
}

/// How much of a damaged file was read.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Recovery {
    /// Where the last complete record ends.
    pub offset: u64,
    pub file_len: u64,
    pub messages: u64,
    pub reason: String,
}

/// One topic of a bag, merged across the files of a split bag.
#[derive(Debug, Clone)]
pub struct Topic {
    pub name: String,
    /// As recorded (`sensor_msgs/msg/JointState`).
    pub type_name: String,
    pub message_encoding: String,
    /// Messages in the files (from their statistics, or counted).
    pub count: u64,
    /// Offered as transient-local (latched) in any of its files.
    pub latched: bool,
    /// How to decode it, or why it cannot be.
    pub decoder: Result<Arc<DecodePlan>, String>,
}

/// A message handed to a [`Bag::read`] visitor, borrowing the mapped file.
pub struct Message<'a> {
    pub topic: &'a Topic,
    pub log_time: u64,
    pub publish_time: u64,
    pub sequence: u32,
    pub data: &'a [u8],
    pub file: &'a Path,
    pub offset: u64,
}

impl<'a> Message<'a> {
    /// The decode plan of this message's topic (only decodable topics reach a visitor).
    pub fn plan(&self) -> &'a DecodePlan {
        match &self.topic.decoder {
            Ok(p) => p,
            Err(_) => unreachable!("Bag::read only visits decodable topics"),
        }
    }

    /// The whole message as a value tree; errors name the file, topic and offset.
    ///
    /// A payload with bytes left over after the last field (beyond alignment padding) is an
    /// error too: the definition does not describe it, and its reading would be wrong.
    pub fn decode(&self) -> Result<Value<'a>, BagError> {
        let (value, used) = self
            .plan()
            .decode_counted(self.data)
            .map_err(|e| self.error(e))?;
        let left = self.data.len() - used;
        if left >= 8 {
            return Err(self.error(CdrError {
                offset: used,
                reason: format!(
                    "{left} bytes left after the last field: the definition of {} does not match the payload",
                    self.topic.type_name
                ),
            }));
        }
        Ok(value)
    }

    /// Wraps a decode error with where this message is.
    pub fn error(&self, source: CdrError) -> BagError {
        BagError::Decode {
            path: self.file.to_path_buf(),
            topic: self.topic.name.clone(),
            offset: self.offset,
            source,
        }
    }
}

/// The storage of one file of a bag.
enum Storage {
    Mcap(Box<McapFile>),
    Db3(Box<db3::Db3File>),
}

struct BagFile {
    storage: Storage,
    /// File-local channel id -> index into [`Bag::topics`].
    topic_of: BTreeMap<u16, usize>,
}

/// Options for opening a bag.
#[derive(Debug, Clone, Default)]
pub struct OpenOptions {
    /// Extra directories of `.msg` files, searched before the shipped ones.
    pub msg_paths: Vec<PathBuf>,
}

/// An open recording: one file or a rosbag2 directory of split files.
pub struct Bag {
    path: PathBuf,
    files: Vec<BagFile>,
    topics: Vec<Topic>,
    metadata: Option<Metadata>,
    warnings: Vec<String>,
}

impl Bag {
    pub fn open(path: impl AsRef<Path>) -> Result<Self, BagError> {
        Self::open_with(path, &OpenOptions::default())
    }

    pub fn open_with(path: impl AsRef<Path>, options: &OpenOptions) -> Result<Self, BagError> {
        let path = path.as_ref();
        let (metadata, files) = if path.is_dir() {
            let meta = Metadata::read_dir(path)?;
            let files = meta.files(path);
            (Some(meta), files)
        } else {
            (None, vec![path.to_path_buf()])
        };
        let storages = files
            .iter()
            .map(|f| open_storage(f).map(|s| (f.clone(), s)))
            .collect::<Result<Vec<_>, _>>()?;
        Self::from_storages(path, metadata, storages, options)
    }

    /// A bag from MCAP bytes in memory; `label` names it in errors.
    pub fn from_mcap_bytes(label: impl AsRef<Path>, data: Vec<u8>) -> Result<Self, BagError> {
        let label = label.as_ref();
        let storage = Storage::Mcap(Box::new(McapFile::from_vec(label, data)?));
        Self::from_storages(
            label,
            None,
            vec![(label.to_path_buf(), storage)],
            &OpenOptions::default(),
        )
    }

    fn from_storages(
        path: &Path,
        metadata: Option<Metadata>,
        storages: Vec<(PathBuf, Storage)>,
        options: &OpenOptions,
    ) -> Result<Self, BagError> {
        let mut library = None;
        let mut bag = Bag {
            path: path.to_path_buf(),
            files: Vec::new(),
            topics: Vec::new(),
            metadata,
            warnings: Vec::new(),
        };
        for (file, storage) in storages {
            let mut topic_of = BTreeMap::new();
            let (channels, counts): (Vec<(u16, ChannelSpec)>, BTreeMap<u16, u64>) = match &storage {
                Storage::Mcap(m) => {
                    if let Some(r) = &m.recovery {
                        bag.warn(format!(
                            "{}: truncated at byte {} of {} ({}); recovered {} messages",
                            file.display(),
                            r.offset,
                            r.file_len,
                            r.reason,
                            r.messages
                        ));
                    }
                    (
                        m.channels().iter().map(|(k, v)| (*k, v.clone())).collect(),
                        m.stats.counts.clone(),
                    )
                }
                Storage::Db3(d) => (d.channels.clone(), d.counts.clone()),
            };
            for (id, spec) in channels {
                let count = counts.get(&id).copied().unwrap_or(0);
                let idx = match bag.topics.iter().position(|t| t.name == spec.topic) {
                    Some(i) => {
                        if bag.topics[i].type_name != spec.type_name {
                            bag.warn(format!(
                                "{}: topic {} is {} here but {} in an earlier file; keeping {}",
                                file.display(),
                                spec.topic,
                                spec.type_name,
                                bag.topics[i].type_name,
                                bag.topics[i].type_name
                            ));
                        }
                        bag.topics[i].count += count;
                        bag.topics[i].latched |= spec.latched;
                        i
                    }
                    None => {
                        let decoder = match &storage {
                            Storage::Mcap(_) => plan_from_schema(&spec),
                            Storage::Db3(d) => {
                                let lib = library.get_or_insert_with(|| {
                                    MsgLibrary::with_paths(&options.msg_paths)
                                });
                                d.plan(&spec, lib)
                            }
                        };
                        if let Err(why) = &decoder {
                            bag.warn(format!(
                                "{}: skipping topic {} ({}): {why}",
                                file.display(),
                                spec.topic,
                                spec.type_name
                            ));
                        }
                        bag.topics.push(Topic {
                            name: spec.topic.clone(),
                            type_name: spec.type_name.clone(),
                            message_encoding: spec.message_encoding.clone(),
                            count,
                            latched: spec.latched,
                            decoder,
                        });
                        bag.topics.len() - 1
                    }
                };
                topic_of.insert(id, idx);
            }
            bag.files.push(BagFile { storage, topic_of });
        }
        // A directory's metadata.yaml has the QoS too, also where a converted file lost it.
        let from_yaml: Vec<String> = bag
            .metadata
            .iter()
            .flat_map(|m| m.latched_topics())
            .collect();
        for t in &mut bag.topics {
            t.latched |= from_yaml.contains(&t.name);
        }
        Ok(bag)
    }

    fn warn(&mut self, w: String) {
        tracing::warn!("{w}");
        self.warnings.push(w);
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    pub fn topics(&self) -> &[Topic] {
        &self.topics
    }

    pub fn topic(&self, name: &str) -> Option<&Topic> {
        self.topics.iter().find(|t| t.name == name)
    }

    /// Warnings from opening: skipped channels, recovered truncations, type conflicts.
    pub fn warnings(&self) -> &[String] {
        &self.warnings
    }

    /// The rosbag2 `metadata.yaml`, for a directory.
    pub fn metadata(&self) -> Option<&Metadata> {
        self.metadata.as_ref()
    }

    /// The files of the bag, in read order.
    pub fn files(&self) -> Vec<&Path> {
        self.files
            .iter()
            .map(|f| match &f.storage {
                Storage::Mcap(m) => m.path(),
                Storage::Db3(d) => d.path.as_path(),
            })
            .collect()
    }

    /// Total size of the bag's files in bytes.
    pub fn size(&self) -> u64 {
        self.files
            .iter()
            .map(|f| match &f.storage {
                Storage::Mcap(m) => m.len(),
                Storage::Db3(d) => d.len,
            })
            .sum()
    }

    /// Earliest and latest log time over all files.
    pub fn time_range(&self) -> Option<(u64, u64)> {
        let mut range: Option<(u64, u64)> = None;
        for f in &self.files {
            let r = match &f.storage {
                Storage::Mcap(m) => m.stats.start_ns.zip(m.stats.end_ns),
                Storage::Db3(d) => d.time_range,
            };
            if let Some((s, e)) = r {
                range = Some(range.map_or((s, e), |(a, b)| (a.min(s), b.max(e))));
            }
        }
        range
    }

    /// Chunk compressions in use (`none` for uncompressed chunks, `sqlite3` for `.db3`).
    pub fn compression(&self) -> Vec<String> {
        let mut out = std::collections::BTreeSet::new();
        for f in &self.files {
            match &f.storage {
                Storage::Mcap(m) => {
                    for c in &m.stats.compressions {
                        out.insert(if c.is_empty() {
                            "none".to_string()
                        } else {
                            c.clone()
                        });
                    }
                    if m.stats.compressions.is_empty() {
                        out.insert("unchunked".to_string());
                    }
                }
                Storage::Db3(_) => {
                    out.insert("sqlite3".to_string());
                }
            }
        }
        out.into_iter().collect()
    }

    /// Visits every message of a decodable topic that passes `filter`, file after file, in
    /// file order. The visitor returns [`Flow::Stop`] to end early.
    pub fn read<E: From<BagError>>(
        &self,
        filter: &Filter,
        mut visit: impl FnMut(Message<'_>) -> Result<Flow, E>,
    ) -> Result<(), E> {
        let decodable: Vec<String> = self
            .topics
            .iter()
            .filter(|t| t.decoder.is_ok() && filter.wants_topic(&t.name))
            .map(|t| t.name.clone())
            .collect();
        let file_filter = Filter {
            topics: Some(decodable),
            ..filter.clone()
        };
        let mut user_error = None;
        for f in &self.files {
            let mut stop = false;
            let mut on_raw = |raw: RawMessage<'_>, path: &Path| -> Result<Flow, BagError> {
                let Some(&ti) = f.topic_of.get(&raw.channel) else {
                    return Ok(Flow::Continue);
                };
                let topic = &self.topics[ti];
                if topic.decoder.is_err() {
                    return Ok(Flow::Continue);
                }
                let msg = Message {
                    topic,
                    log_time: raw.log_time,
                    publish_time: raw.publish_time,
                    sequence: raw.sequence,
                    data: raw.data,
                    file: path,
                    offset: raw.offset,
                };
                match visit(msg) {
                    Ok(Flow::Continue) => Ok(Flow::Continue),
                    Ok(Flow::Stop) => {
                        stop = true;
                        Ok(Flow::Stop)
                    }
                    Err(e) => {
                        user_error = Some(e);
                        stop = true;
                        Ok(Flow::Stop)
                    }
                }
            };
            let result = match &f.storage {
                Storage::Mcap(m) => m.read(&file_filter, &mut |raw| on_raw(raw, m.path())),
                Storage::Db3(d) => d.read(&file_filter, &mut |raw| on_raw(raw, &d.path)),
            };
            if let Some(e) = user_error.take() {
                return Err(e);
            }
            result?;
            if stop {
                break;
            }
        }
        Ok(())
    }
}

fn open_storage(file: &Path) -> Result<Storage, BagError> {
    let ext = file.extension().and_then(|e| e.to_str()).unwrap_or("");
    if ext == "db3" {
        return Ok(Storage::Db3(Box::new(db3::Db3File::open(file)?)));
    }
    let sqlite = crate::sqlite_file::is_sqlite(file).map_err(|source| BagError::Io {
        path: file.to_path_buf(),
        source,
    })?;
    if sqlite {
        return Ok(Storage::Db3(Box::new(db3::Db3File::open(file)?)));
    }
    Ok(Storage::Mcap(Box::new(McapFile::open(file)?)))
}

/// The decode plan for an MCAP channel from the schema stored with it.
fn plan_from_schema(spec: &ChannelSpec) -> Result<Arc<DecodePlan>, String> {
    if spec.message_encoding != "cdr" {
        return Err(format!(
            "message encoding `{}` is not cdr",
            spec.message_encoding
        ));
    }
    if spec.type_name.is_empty() {
        return Err("the channel has no schema".into());
    }
    if spec.schema.is_empty() {
        return Err("the schema is empty".into());
    }
    if spec.schema_encoding != "ros2msg" {
        return Err(format!(
            "schema encoding `{}` is not ros2msg",
            spec.schema_encoding
        ));
    }
    let text =
        std::str::from_utf8(&spec.schema).map_err(|_| "the schema is not UTF-8".to_string())?;
    if text.lines().any(|l| l.trim() == "---") {
        return Err("the schema is .srv text (request --- response), not a message".into());
    }
    let mut registry = Registry::default();
    registry
        .add_concatenated(&spec.type_name, text)
        .map_err(|e| e.to_string())?;
    DecodePlan::compile(&registry, &spec.type_name)
        .map(Arc::new)
        .map_err(|e| e.to_string())
}

/// Bytes on disk of a file, or of everything under a directory (a rosbag2 bag, a dataset);
/// what cannot be read counts 0.
pub fn disk_size(path: &Path) -> u64 {
    if path.is_dir() {
        std::fs::read_dir(path)
            .map(|d| d.flatten().map(|e| disk_size(&e.path())).sum())
            .unwrap_or(0)
    } else {
        std::fs::metadata(path).map(|m| m.len()).unwrap_or(0)
    }
}
