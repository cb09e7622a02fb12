//! The live side of ROS 2, with no ROS installed: [`play`] publishes a recorded bag over
//! DDS in real time, [`record`] writes what a domain publishes to a bag, and [`drive`] runs the policy as a node, subscribed to a robot's
//! sensors and publishing its joint commands (`ros2-client` on RustDDS; messages travel as
//! the CDR our own codec reads and writes, under ROS 2's middleware names, [`dds`]).

pub mod dds;
mod drive;
mod drive_report;
mod engine_worker;
mod play;
mod record;

use crate::bag::{BagError, CdrError};
use crate::import::ImportError;
use crate::model::ModelError;

pub use dds::{DdsError, Domain};
pub use drive::{drive, DriveOptions};
pub use drive_report::{DriveEvent, DriveReport, Status};
pub use play::{play, PlayOptions, PlayReport};
pub use record::{record, RecordOptions, RecordReport};

/// Why `play`, `record` or `drive` stopped with an error.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Ros2Error {
    #[error(transparent)]
    Dds(#[from] DdsError),
    #[error(transparent)]
    Bag(#[from] BagError),
    #[error(transparent)]
    Import(#[from] ImportError),
    #[error(transparent)]
    Model(#[from] ModelError),
    #[error(transparent)]
    Write(#[from] crate::bag::WriteError),
    #[error("{topic}: encoding a message: {source}")]
    Encode { topic: String, source: CdrError },
    #[error("{0}")]
    Usage(String),
    #[error("stopped before it started")]
    Stopped,
    #[error("the inference thread: {0}")]
    Engine(String),
}
