//! Tools over stored datasets: pictures of windows, export back to MCAP, conversion.

pub mod convert;
pub mod export;
pub mod window_png;
