//! Pass two begun beside pass one: while pass one reads the bag on one core, the first
//! segment's kept frames are read and converted on the other as pass one settles them.
//!
//! The store cannot take them yet (the recording's name and content hash are known only
//! when pass one ends), so they wait in memory, up to [`BUDGET`] bytes; pass two then hands
//! them to the store first and converts only the frames after them.

use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::Receiver;

use super::extract::Topics;
use super::{FrameReader, ImportOptions, ImportProfile};
use crate::bag::{Bag, Filter, Flow, OpenOptions};
use crate::frame::{FrameEncoding, FrameError};

/// The most converted bytes held for the store: 46 raw frames for SQLite, about 680 JPEG
/// frames (a minute at 10 Hz) for Parquet.
pub const BUDGET: usize = 32 << 20;

/// One frame converted early: its ordinal among the camera topic's messages, and its stored
/// bytes with the camera size it came from.
pub struct Early {
    pub(super) ordinal: u64,
    pub(super) stored: Result<(Vec<u8>, (u32, u32)), FrameError>,
}

/// Converts, in frame order, the frames whose ordinals `kept` tells (the first segment's
/// kept frames, as [`BagImport::read`](super::BagImport::read) tells them), until `stop`
/// is set (pass one has ended: pass two, in parallel, is faster than this one thread),
/// `kept` closes, one comes out of file order, or `BUDGET` bytes are converted. Reads the bag at
/// `path` through an opening of its own (a `.db3` bag's connection cannot be shared). Any
/// failure just ends it: pass two reads and converts whatever is left, and reports errors.
pub fn convert(
    path: &Path,
    profile: &ImportProfile,
    options: &ImportOptions,
    encoding: FrameEncoding,
    kept: Receiver<u64>,
    stop: &AtomicBool,
) -> Vec<Early> {
    lowest_priority();
    let mut out = Vec::new();
    let open = OpenOptions {
        msg_paths: options.msg_paths.clone(),
    };
    let Ok(bag) = Bag::open_with(path, &open) else {
        return out;
    };
    let topic = match Topics::choose(bag.path(), bag.topics(), profile, options) {
        Ok(Topics {
            images: Some(t), ..
        }) => t,
        _ => return out,
    };
    let Ok(mut reader) = FrameReader::new(topic) else {
        return out;
    };
    let mut next = kept.recv().ok();
    let (mut ordinal, mut bytes) = (0u64, 0usize);
    let _ = bag.read(
        &Filter::topics([topic.name.clone()]),
        |m| -> Result<Flow, super::ImportError> {
            let this = ordinal;
            ordinal += 1;
            if stop.load(Ordering::Relaxed) {
                return Ok(Flow::Stop);
            }
            match next {
                Some(want) if want == this => {}
                Some(want) if want > this => return Ok(Flow::Continue),
                // Closed, or a frame before this one: pass two takes it from here.
                _ => return Ok(Flow::Stop),
            }
            let stored = encoding.store(&reader.read(&m)?);
            bytes += stored.as_ref().map_or(0, |s| s.0.len());
            out.push(Early {
                ordinal: this,
                stored,
            });
            next = kept.recv().ok();
            Ok(if next.is_some() && bytes < BUDGET {
                Flow::Continue
            } else {
                Flow::Stop
            })
        },
    );
    tracing::debug!(frames = out.len(), bytes, "converted beside pass one");
    out
}

/// Puts this thread last in the scheduler's queue (nice 19): it is to take only a core that
/// pass one and the content hash leave idle, never to slow them (a bag already imported
/// throws its work away).
fn lowest_priority() {
    #[cfg(target_os = "linux")]
    // SAFETY: plain syscalls about the calling thread (Linux's nice value is a thread's);
    // a failure leaves its priority as it was.
    unsafe {
        let thread = libc::syscall(libc::SYS_gettid) as libc::id_t;
        libc::setpriority(libc::PRIO_PROCESS, thread, 19);
    }
}
