//! soccerdata: ROS 2 robot-soccer recordings, read exactly and fast.
//!
//! ```
//! use soccerdata::bag::{Bag, Filter, Flow};
//!
//! let bag = Bag::open("fixtures/sample.mcap")?;
//! let mut joint_states = 0;
//! bag.read(&Filter::topics(["/joint_states"]), |msg| {
//!     let value = msg.decode()?;
//!     assert!(value.get("position").is_some());
//!     joint_states += 1;
//!     Ok::<_, soccerdata::bag::BagError>(Flow::Continue)
//! })?;
//! assert!(joint_states > 0);
//! # Ok::<(), soccerdata::bag::BagError>(())
//! ```

pub mod bag;
pub mod bench;
#[doc(hidden)]
pub mod faults;
#[doc(hidden)]
pub mod fuzzing;
pub mod import;
pub mod joints;
pub mod recording;
pub mod resample;
pub mod store;
pub mod synth;
pub mod tools;
pub mod window;
