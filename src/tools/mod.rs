//! Tools over stored datasets: pictures of windows, export back to MCAP, conversion, the
//! standing-still filter, statistics.

pub mod convert;
pub mod export;
pub mod filter;
pub mod report;
pub mod stats;
pub mod window_png;
