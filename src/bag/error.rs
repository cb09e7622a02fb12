//! The bag layer's one error type: every variant says which file and where.

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum BagError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: not an MCAP file, a .db3 file or a rosbag2 directory ({reason})")]
    NotABag { path: PathBuf, reason: String },
    #[error("{path}: byte {offset}: {reason}")]
    Corrupt {
        path: PathBuf,
        offset: u64,
        reason: String,
    },
    #[error("{path}: nothing could be recovered: {reason}")]
    Unrecoverable { path: PathBuf, reason: String },
    #[error("{path}: {reason}")]
    Metadata { path: PathBuf, reason: String },
    #[error("{path}: sqlite: {source}")]
    Sqlite {
        path: PathBuf,
        #[source]
        source: rusqlite::Error,
    },
    #[error("schema of {type_name}: {reason}")]
    Schema { type_name: String, reason: String },
    #[error("{path}: topic {topic}, message at byte {offset}: {source}")]
    Decode {
        path: PathBuf,
        topic: String,
        offset: u64,
        #[source]
        source: super::cdr::CdrError,
    },
    #[error("{path}: topic {topic}: {reason}")]
    Channel {
        path: PathBuf,
        topic: String,
        reason: String,
    },
}
