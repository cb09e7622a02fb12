//! soccerdata: ROS 2 robot-soccer recordings, read exactly, resampled causally, stored as
//! Parquet shards or SoccerDiffusion-compatible SQLite, and served as training windows.
//!
//! A bag, imported, opened as a dataset, one window taken:
//!
//! ```
//! use std::sync::Arc;
//! use soccerdata::bag::{Bag, BagError, Filter, Flow};
//! use soccerdata::import::{self, ImportOptions, ImportProfile, ImportStatus};
//! use soccerdata::store::{self, dataset::Dataset, Format};
//! use soccerdata::window::{WindowSpec, Windows};
//!
//! // Read: every joint state of the embedded sample, decoded from the bag's own schema.
//! let bag = Bag::open("fixtures/sample.mcap")?;
//! let mut states = 0;
//! bag.read(&Filter::topics(["/joint_states"]), |msg| {
//!     assert!(msg.decode()?.get("position").is_some());
//!     states += 1;
//!     Ok::<_, BagError>(Flow::Continue)
//! })?;
//! assert_eq!(states, 2400);
//!
//! // Import: causally resampled onto the 50 Hz and 10 Hz grids, written as Parquet.
//! let out = std::env::temp_dir().join(format!("soccerdata-doc-{}", std::process::id()));
//! let profile = ImportProfile::load("bit-bots")?;
//! let dataset = store::create(&out, Format::Parquet, 90)?;
//! let outcomes = import::import_all(
//!     &["fixtures/sample.mcap".into()],
//!     &profile,
//!     &ImportOptions::default(),
//!     dataset.as_ref(),
//!     false,
//!     &indicatif::MultiProgress::with_draw_target(indicatif::ProgressDrawTarget::hidden()),
//! );
//! assert_eq!(outcomes[0].status, ImportStatus::Imported);
//!
//! // Serve: a window of 2 s of history, ten frames and a 0.2 s target.
//! let windows = Windows::new(Arc::new(Dataset::open(&out)?), WindowSpec::default())?;
//! let w = windows.window(0, 300)?;
//! assert_eq!((w.joint_state.len(), w.target.len(), w.images.len()), (100 * 20, 10 * 20, 10 * 224 * 224 * 3));
//! # std::fs::remove_dir_all(&out)?;
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

pub mod bag;
mod faults;
pub mod frame;
#[cfg(feature = "test-support")]
#[doc(hidden)]
pub mod fuzzing;
pub mod import;
pub mod joints;
pub mod model;
pub mod names;
pub mod orientation;
pub mod recording;
pub mod resample;
pub mod rng;
pub mod still;
pub mod store;
pub mod synth;
pub mod tools;
pub mod window;
