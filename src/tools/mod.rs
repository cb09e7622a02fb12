//! Tools over stored datasets: pictures of windows, export back to MCAP, conversion, the
//! standing-still filter, statistics.

mod convert;
mod export;
mod filter;
mod report;
mod stats;
mod window_png;

pub use convert::{copy_into, Copied, CopyStatus};
pub use export::{export, ExportError};
pub use filter::{filter, min_still_ticks, FilterReport, RecordingStill};
pub use report::html_report;
pub use stats::{
    event, stats, Durations, FrameCoverage, RecordingRow, Samples, Stats, Table, FRESH_NS,
};
pub use window_png::window_picture;
