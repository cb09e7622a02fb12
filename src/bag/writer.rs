//! Writing ROS 2 MCAP files: schemas from a [`MsgLibrary`], messages CDR-encoded from
//! [`Value`]s, per-channel sequence numbers, and the file written under a temporary name
//! and renamed into place only when complete (an interrupted write leaves nothing behind
//! that looks finished). The fixture generator, `export` and `replay` all write through it.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use super::{CdrError, DecodePlan, MsgLibrary, Value};

/// Why a bag could not be written.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum WriteError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: mcap: {source}")]
    Mcap {
        path: PathBuf,
        source: mcap::McapError,
    },
    #[error("{path}: topic {topic}: {source}")]
    Encode {
        path: PathBuf,
        topic: String,
        source: CdrError,
    },
    #[error("{path}: topic {topic}: {source}")]
    Schema {
        path: PathBuf,
        topic: String,
        source: Box<super::BagError>,
    },
}

/// How the file is laid out.
#[derive(Debug, Clone)]
pub struct WriterOptions {
    /// The MCAP header's `library` field.
    pub library: String,
    pub compression: Option<mcap::Compression>,
    /// Uncompressed chunk size in bytes.
    pub chunk_size: Option<u64>,
    /// Messages outside chunks (no chunk indexes, no compression) when false.
    pub use_chunks: bool,
}

impl WriterOptions {
    /// Zstd chunks of mcap's default size.
    pub fn new(library: &str) -> Self {
        WriterOptions {
            library: library.to_string(),
            compression: Some(mcap::Compression::Zstd),
            chunk_size: None,
            use_chunks: true,
        }
    }
}

/// A channel added to the writer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub struct TopicId(usize);

struct Channel {
    id: u16,
    topic: String,
    plan: DecodePlan,
    sequence: u32,
    messages: u64,
}

/// A ROS 2 MCAP being written to `path`.
pub struct BagWriter {
    path: PathBuf,
    tmp: PathBuf,
    mcap: mcap::Writer<BufWriter<File>>,
    channels: Vec<Channel>,
}

impl BagWriter {
    /// Starts `path` (written as `path.mcap.partial` until [`BagWriter::finish`]).
    pub fn create(path: &Path, options: &WriterOptions) -> Result<Self, WriteError> {
        let tmp = path.with_extension("mcap.partial");
        let file = File::create(&tmp).map_err(|source| WriteError::Io {
            path: tmp.clone(),
            source,
        })?;
        let mcap = mcap::WriteOptions::new()
            .profile("ros2")
            .library(&options.library)
            .compression(options.compression)
            .chunk_size(options.chunk_size)
            .use_chunks(options.use_chunks)
            .create(BufWriter::new(file))
            .map_err(|source| WriteError::Mcap {
                path: path.to_path_buf(),
                source,
            })?;
        Ok(BagWriter {
            path: path.to_path_buf(),
            tmp,
            mcap,
            channels: Vec::new(),
        })
    }

    fn mcap_err(&self) -> impl FnOnce(mcap::McapError) -> WriteError + '_ {
        |source| WriteError::Mcap {
            path: self.path.clone(),
            source,
        }
    }

    /// Adds `topic` of ROS 2 type `type_name` (e.g. `sensor_msgs/msg/JointState`), its
    /// schema and encoder taken from `lib`; `metadata` is the channel's (rosbag2 writes its
    /// QoS profiles there).
    pub fn add_topic(
        &mut self,
        lib: &MsgLibrary,
        topic: &str,
        type_name: &str,
        metadata: &BTreeMap<String, String>,
    ) -> Result<TopicId, WriteError> {
        let schema_err = |source| WriteError::Schema {
            path: self.path.clone(),
            topic: topic.to_string(),
            source: Box::new(source),
        };
        let text = lib.schema_text(type_name).map_err(schema_err)?;
        let plan = DecodePlan::compile(&lib.registry, type_name).map_err(schema_err)?;
        let schema = self
            .mcap
            .add_schema(type_name, "ros2msg", text.as_bytes())
            .map_err(self.mcap_err())?;
        let id = self
            .mcap
            .add_channel(schema, topic, "cdr", metadata)
            .map_err(self.mcap_err())?;
        self.channels.push(Channel {
            id,
            topic: topic.to_string(),
            plan,
            sequence: 0,
            messages: 0,
        });
        Ok(TopicId(self.channels.len() - 1))
    }

    /// Writes one message given as a value of the topic's type.
    pub fn write(
        &mut self,
        topic: TopicId,
        log_time: u64,
        publish_time: u64,
        value: &Value<'_>,
    ) -> Result<(), WriteError> {
        let c = &self.channels[topic.0];
        let data = c.plan.encode(value).map_err(|source| WriteError::Encode {
            path: self.path.clone(),
            topic: c.topic.clone(),
            source,
        })?;
        self.write_cdr(topic, log_time, publish_time, &data)
    }

    /// Writes one message already CDR-encoded (encapsulation header first, as MCAP's `cdr`
    /// messages are): `record` keeps the bytes as they arrived.
    pub fn write_cdr(
        &mut self,
        topic: TopicId,
        log_time: u64,
        publish_time: u64,
        data: &[u8],
    ) -> Result<(), WriteError> {
        let c = &mut self.channels[topic.0];
        c.sequence += 1;
        c.messages += 1;
        let header = mcap::records::MessageHeader {
            channel_id: c.id,
            sequence: c.sequence,
            log_time,
            publish_time,
        };
        self.mcap
            .write_to_known_channel(&header, data)
            .map_err(self.mcap_err())
    }

    /// Messages written so far, per topic.
    pub fn counts(&self) -> BTreeMap<String, u64> {
        let mut out = BTreeMap::new();
        for c in &self.channels {
            *out.entry(c.topic.clone()).or_insert(0) += c.messages;
        }
        out
    }

    /// Completes the file, syncs it, lets `last` touch it (the fixture generator truncates
    /// files to imitate crashed recorders) and renames it into place; returns its size.
    pub fn finish_with(
        mut self,
        last: impl FnOnce(&File) -> std::io::Result<()>,
    ) -> Result<u64, WriteError> {
        self.mcap.finish().map_err(self.mcap_err())?;
        let io = |source| WriteError::Io {
            path: self.tmp.clone(),
            source,
        };
        let file = self
            .mcap
            .into_inner()
            .into_inner()
            .map_err(|e| io(e.into_error()))?;
        file.sync_all().map_err(io)?;
        last(&file).map_err(io)?;
        let bytes = file.metadata().map_err(io)?.len();
        drop(file);
        std::fs::rename(&self.tmp, &self.path).map_err(io)?;
        Ok(bytes)
    }

    /// Completes the file and renames it into place; returns its size.
    pub fn finish(self) -> Result<u64, WriteError> {
        self.finish_with(|_| Ok(()))
    }
}
