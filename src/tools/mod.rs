//! Tools over stored datasets: pictures of windows, export back to MCAP, conversion.

pub mod convert;
pub mod export;
pub mod report;
pub mod stats;
pub mod still;
pub mod window_png;
