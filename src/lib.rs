//! soccerdata: ROS 2 robot-soccer recordings, read exactly, resampled causally, stored as
//! Parquet shards or SoccerDiffusion-compatible SQLite, and served as training windows.
//!
//! A bag, imported, opened as a dataset, one window taken:
//!
//! ```
//! use std::sync::Arc;
//! use soccerdata::bag::{Bag, BagError, Filter, Flow};
//! use soccerdata::import::{self, ImportOptions, ImportProfile, ImportStatus};
//! use soccerdata::store::{self, Dataset, Format};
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
//! // Import: resampled onto the 50 Hz grid (frames at their own times), as Parquet.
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

//!
//! # The public API, layer by layer
//!
//! Data flows one way and so do the dependencies (`docs/architecture.md`; checked by
//! `tests/architecture.rs`):
//!
//! - **Data model**, shared by all: [`joints`] (the canonical 20 joints), [`recording`]
//!   ([`Recording`](recording::Recording), its 50 Hz [`Ticks`](recording::Ticks), the grid
//!   rates, the import's [`Anomalies`](recording::Anomalies)), [`frame`] (camera frames:
//!   decode, resize, JPEG, [`FrameEncoding`](frame::FrameEncoding)), [`still`] (the
//!   standing-still rule), [`rng`], [`names`]. Inside the crate: `orientation` (quaternions
//!   to roll and pitch) and `resample` (grids and the causal hold).
//! - [`bag`]: [`Bag::open`](bag::Bag::open) and [`Bag::read`](bag::Bag::read) for MCAP,
//!   `.db3` and rosbag2 directories; [`Projection`](bag::Projection)s for the fields an
//!   import needs; [`BagWriter`](bag::BagWriter) for ROS 2 MCAP output.
//! - [`store`]: [`store::create`] gives a [`DatasetWriter`](store::DatasetWriter) (Parquet
//!   or SQLite); [`Dataset::open`](store::Dataset::open) reads either, and SoccerDiffusion's
//!   own databases.
//! - [`import`]: [`ImportProfile`](import::ImportProfile)s, [`import_all`](import::import_all)
//!   (bags into a store), [`BagImport::open`](import::BagImport::open) and
//!   [`frames`](import::frames) for one bag in memory.
//! - [`window`]: [`Windows`](window::Windows) serves a [`Window`](window::Window) or a
//!   shuffled [`Batch`](window::Batch) stream from a dataset.
//! - [`synth`]: [`write_fixture`](synth::write_fixture) writes a generated bag.
//! - [`tools`]: [`stats`](tools::stats), [`html_report`](tools::html_report),
//!   [`filter`](tools::filter), [`export`](tools::export), [`copy_into`](tools::copy_into).
//! - [`lerobot`]: [`export`](lerobot::export) writes a dataset as a LeRobotDataset v3.0
//!   (Parquet rows, an H.264 MP4 of the camera, LeRobot's statistics).
//! - [`picture`] draws a window ([`window_picture`](picture::window_picture)), sampled
//!   futures ([`sample_picture`](picture::sample_picture)), loss curves
//!   ([`loss_svg`](picture::loss_svg)).
//! - [`model`]: [`Config`](model::Config), [`train`](model::train),
//!   [`distill`](model::distill), [`Trained`](model::Trained) (load, sample),
//!   [`Engine`](model::Engine) and [`Player`](model::Player) for live control,
//!   [`replay`](model::replay); the network and the schedule for checking against other
//!   implementations.
//! - [`ros2`]: the policy as a live ROS 2 node ([`drive`](ros2::drive)) and a bag published
//!   over DDS ([`play`](ros2::play)), with no ROS installed.
//!
//! Every error is a typed enum carrying the file it is about; the `soccerdata` binary adds
//! context and prints the chain.

pub mod bag;
mod faults;
pub mod frame;
#[cfg(feature = "test-support")]
#[doc(hidden)]
pub mod fuzzing;
pub mod huge_pages;
pub mod import;
pub mod joints;
pub mod lerobot;
pub mod model;
pub mod names;
mod orientation;
pub mod picture;
pub mod recording;
mod resample;
pub mod rng;
pub mod ros2;
mod sqlite_file;
pub mod still;
pub mod store;
pub mod synth;
pub mod tools;
pub mod window;
