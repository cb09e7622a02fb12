//! Tools over stored datasets: export back to MCAP, conversion, the
//! standing-still filter, statistics.

mod convert;
mod export;
mod filter;
mod layout;
mod report;
mod stats;

pub use convert::{copy_into, Copied, CopyStatus};
pub use export::{export, layout_path, ExportError};
pub use filter::{filter, min_still_ticks, FilterReport, RecordingStill};
pub use layout::{foxglove_layout, Topics};
pub use report::html_report;
pub use stats::{
    event, stats, Durations, FrameCoverage, RecordingRow, Samples, Stats, Table, FRESH_NS,
};
