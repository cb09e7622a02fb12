//! Import: bags to causally resampled recordings, written to a dataset.
//!
//! Pass one (`extract`) reads every synchronized sample through projections and hands each
//! on to `build` once no later message can precede it; `build` resamples each segment of
//! the bag onto the 50 Hz grid as the samples come and picks the camera frames kept (each
//! at its own time, a fast camera thinned), its ticks spooled to a file beside the dataset
//! until the commit ([`TickSpool`]); pass two ([`frames`]) reads only those frames and
//! converts them in parallel, streaming them to the store, after the first of them were
//! converted beside pass one ([`early`]).

mod array_job;
mod batch;
pub(crate) mod build;
pub mod early;
pub(crate) mod extract;
mod live;
mod profile;

use std::path::{Path, PathBuf};
use std::sync::mpsc::Sender;

use rayon::prelude::*;

pub use array_job::{array_shard, ArrayJobError};
pub use batch::{import_all, shard, BagOutcome, ImportStatus, RecordingOutcome};
pub use live::{LiveInputs, Waiting};
pub use profile::{GameStateRule, ImportProfile, ImuRule, ImuSourceRule, TimeSource, Topics};

use crate::bag::{Bag, BagError, Filter, Flow, OpenOptions, Projection};
use crate::frame::{FrameEncoding, FrameError, RecordedFrame};
use crate::recording::Recording;
use crate::store::{TickRows, TickSpool};

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ImportError {
    #[error(transparent)]
    Bag(#[from] BagError),
    #[error("profile {profile}: {reason}")]
    Profile { profile: String, reason: String },
    #[error("{path}: no {what} topic (the profile looks for {candidates:?})")]
    MissingTopic {
        path: PathBuf,
        what: String,
        candidates: Vec<String>,
    },
    #[error("topic {topic}: {reason}")]
    Schema { topic: String, reason: String },
    #[error("recording {recording}: {reason}")]
    NoSync { recording: String, reason: String },
    #[error("frame: {0}")]
    Frame(#[from] FrameError),
    #[error("recording {recording}: {found} of {expected} frames found in the second pass")]
    FramesMissing {
        recording: String,
        found: u64,
        expected: usize,
    },
    #[error("{0}")]
    Store(#[from] crate::store::StoreError),
}

/// Knobs of an import that are not the profile's.
#[derive(Debug, Clone)]
pub struct ImportOptions {
    /// Read camera frames at all.
    pub images: bool,
    /// Messages up to this much older than the newest are sorted in; older ones dropped.
    pub reorder_window_ns: i64,
    /// A backwards jump larger than this starts a new recording.
    pub split_jump_ns: i64,
    pub jpeg_quality: u8,
    pub msg_paths: Vec<PathBuf>,
    pub location: Option<String>,
    /// Where ticks wait for the commit, so that memory does not grow with the recording:
    /// a directory for files of them ([`TickSpool`]; an import into a dataset spools beside
    /// it), or `None` for memory.
    pub tick_spool: Option<PathBuf>,
}

impl Default for ImportOptions {
    fn default() -> Self {
        ImportOptions {
            images: true,
            reorder_window_ns: 500_000_000,
            split_jump_ns: 1_000_000_000,
            jpeg_quality: 90,
            msg_paths: Vec::new(),
            location: None,
            tick_spool: None,
        }
    }
}

/// A bag opened for import: its recordings resampled, frames not yet read.
pub struct BagImport {
    pub bag: Bag,
    /// The recordings; the ticks of one are in `spooled` instead when the import spooled
    /// them ([`ImportOptions::tick_spool`]): [`ticks`](Self::ticks) gives either.
    pub recordings: Vec<Recording>,
    spooled: Vec<Option<TickSpool>>,
    /// The first segment's first kept frames, converted while pass one ran ([`early`]).
    early: Vec<early::Early>,
    /// Segments that could not become recordings, with why.
    pub failed_segments: Vec<ImportError>,
}

/// xxh3-128 of the bag's bytes, file after file: the identity used for idempotent imports.
pub fn content_hash(files: &[&Path]) -> Result<(String, u64), BagError> {
    let mut h = xxhash_rust::xxh3::Xxh3::new();
    let mut total = 0;
    for f in files {
        let io = |source| BagError::Io {
            path: f.to_path_buf(),
            source,
        };
        // Read, not mapped: a map of a 4 GB bag would stay resident after hashing.
        let mut file = std::fs::File::open(f).map_err(io)?;
        let mut buf = vec![0u8; 1 << 20];
        loop {
            let n = match std::io::Read::read(&mut file, &mut buf) {
                Ok(0) => break,
                Ok(n) => n,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                Err(e) => return Err(io(e)),
            };
            h.update(&buf[..n]);
            total += n as u64;
        }
    }
    Ok((format!("{:032x}", h.digest128()), total))
}

/// The recording name for a bag path: the file stem, or the directory name.
pub fn recording_name(path: &Path) -> String {
    let base = if path.is_dir() {
        path.file_name()
    } else {
        path.file_stem()
    };
    base.map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "recording".into())
}

impl BagImport {
    /// Opens, hashes and resamples one bag (frames not yet read).
    pub fn open(
        path: &Path,
        profile: &ImportProfile,
        options: &ImportOptions,
    ) -> Result<BagImport, ImportError> {
        let bag = Bag::open_with(
            path,
            &OpenOptions {
                msg_paths: options.msg_paths.clone(),
            },
        )?;
        let files: Vec<_> = bag.files().into_iter().map(Path::to_path_buf).collect();
        let (hashed, read) = hash_while(&files, || {
            BagImport::read(bag, profile, options, &mut |_| {}, None)
        });
        let (hash, bytes) = hashed?;
        let mut import = read?;
        import.identify(&hash, bytes);
        Ok(import)
    }

    /// The ticks of recording `which`, in memory or spooled.
    pub fn ticks(&self, which: usize) -> &dyn TickRows {
        match self.spooled.get(which) {
            Some(Some(spool)) => spool,
            _ => &self.recordings[which].ticks,
        }
    }

    /// Takes frames [`early::convert`] converted for the bag's first segment.
    pub fn converted_early(&mut self, frames: Vec<early::Early>) {
        self.early = frames;
    }

    /// Records the bag's content hash and size ([`content_hash`]) in its recordings.
    pub fn identify(&mut self, hash: &str, bytes: u64) {
        for rec in &mut self.recordings {
            rec.meta.source_hash = hash.to_string();
            rec.meta.source_bytes = bytes;
        }
    }

    /// Pass one and resampling for one opened bag, reporting messages read as it goes, and
    /// telling `first_frames` the ordinal of each kept frame of the bag's first segment as
    /// it settles (for [`early::convert`], which converts them meanwhile). The recordings'
    /// source hash is left empty for [`identify`](Self::identify).
    pub fn read(
        bag: Bag,
        profile: &ImportProfile,
        options: &ImportOptions,
        progress: &mut dyn FnMut(u64),
        first_frames: Option<Sender<u64>>,
    ) -> Result<BagImport, ImportError> {
        let (collected, resampled) =
            extract::read_streams(&bag, profile, options, progress, first_frames)?;
        let files: Vec<String> = bag
            .files()
            .iter()
            .map(|f| f.display().to_string())
            .collect();
        let mut recordings = Vec::new();
        let mut spooled = Vec::new();
        let mut failed_segments = Vec::new();
        for r in resampled.recordings(&collected, &recording_name(bag.path())) {
            match r {
                Ok((mut rec, ticks)) => {
                    if ticks.is_on_disk() {
                        spooled.push(Some(ticks));
                    } else {
                        rec.ticks = ticks.into_ticks()?;
                        spooled.push(None);
                    }
                    rec.meta.source_files = files.clone();
                    rec.meta.profile = profile.name.clone();
                    rec.meta.team = profile.team.clone();
                    rec.meta.robot = profile.robot.clone();
                    rec.meta.location = options.location.clone();
                    rec.meta.team_color = collected
                        .team_color
                        .and_then(team_color_name)
                        .map(str::to_string);
                    rec.meta
                        .report
                        .warnings
                        .extend(bag.warnings().iter().cloned());
                    recordings.push(rec);
                }
                Err(e) => failed_segments.push(e),
            }
        }
        if recordings.is_empty() {
            return Err(failed_segments
                .into_iter()
                .next()
                .unwrap_or(ImportError::NoSync {
                    recording: recording_name(bag.path()),
                    reason: "no segment".into(),
                }));
        }
        Ok(BagImport {
            bag,
            recordings,
            spooled,
            early: Vec::new(),
            failed_segments,
        })
    }
}

/// `work` (pass one) beside the content hash of a bag's `files` on a thread of its own:
/// both read the whole bag, and neither needs the other's result until the end.
pub(crate) fn hash_while<T: Send>(
    files: &[std::path::PathBuf],
    work: impl FnOnce() -> T + Send,
) -> (Result<(String, u64), BagError>, T) {
    std::thread::scope(|s| {
        let hashing = s.spawn(|| {
            let files: Vec<&Path> = files.iter().map(|f| f.as_path()).collect();
            content_hash(&files)
        });
        let done = work();
        let hashed = hashing
            .join()
            .unwrap_or_else(|panic| std::panic::resume_unwind(panic));
        (hashed, done)
    })
}

/// game_controller_hl's team colours (BLUE 0, RED 1, ...), as SoccerDiffusion names them.
fn team_color_name(c: i64) -> Option<&'static str> {
    [
        "BLUE", "RED", "YELLOW", "BLACK", "WHITE", "GREEN", "ORANGE", "PURPLE", "BROWN", "GRAY",
    ]
    .get(usize::try_from(c).ok()?)
    .copied()
}

/// The fields pass two reads from camera messages.
pub const RAW_IMAGE_FIELDS: &[&str] = &["encoding", "width", "height", "step", "data"];
pub const COMPRESSED_IMAGE_FIELDS: &[&str] = &["format", "data"];

/// The fields an import pulls from each message type (its projections), for benchmarks
/// that read a bag the way import does.
pub fn projected_fields(type_name: &str) -> Option<&'static [&'static str]> {
    use extract::{IMU_FIELDS, JOINT_COMMAND_FIELDS, JOINT_STATE_FIELDS, TF_FIELDS};
    Some(match crate::bag::normalize_type_name(type_name).as_str() {
        "sensor_msgs/JointState" => JOINT_STATE_FIELDS,
        "bitbots_msgs/JointCommand" => JOINT_COMMAND_FIELDS,
        "sensor_msgs/Imu" => IMU_FIELDS,
        "tf2_msgs/TFMessage" => TF_FIELDS,
        "sensor_msgs/Image" => RAW_IMAGE_FIELDS,
        "sensor_msgs/CompressedImage" => COMPRESSED_IMAGE_FIELDS,
        "game_controller_hl_interfaces/GameState" => &["game_state", "penalized"],
        _ => return None,
    })
}

/// A frame read for recording `.0` as its frame `.1`.
type ReadFrame = (usize, u32, RecordedFrame);
/// That frame's stored bytes and the camera size it came from.
type Converted = (usize, u32, Result<(Vec<u8>, (u32, u32)), FrameError>);

/// Frames converted in parallel, this many at a time (bounds memory: raw 512x384 frames).
const FRAME_BATCH: usize = 32;

/// Pass two for recording `which` of the bag: reads the frames it keeps, converts them in
/// parallel and hands each to `sink(frame index, bytes)` in frame order, on this thread.
/// Frames converted early ([`BagImport::converted_early`]) go first, unconverted again.
pub fn frames(
    import: &mut BagImport,
    which: usize,
    encoding: FrameEncoding,
    mut sink: impl FnMut(u32, &[u8]) -> Result<(), ImportError>,
) -> Result<(), ImportError> {
    let Some(rec) = import.recordings.get(which) else {
        return Ok(());
    };
    let Some(topic) = rec.meta.topics.get("images").cloned() else {
        return Ok(());
    };
    let mut order = InOrder::new(import.recordings.len());
    // Those of the first segment: the frames it begins with, converted the same way.
    let early = match rec.meta.report.segment {
        0 => std::mem::take(&mut import.early),
        _ => Vec::new(),
    };
    let rec = &import.recordings[which];
    let early: Vec<Converted> = early
        .into_iter()
        .zip(&rec.frame_ordinals)
        .take_while(|(e, &o)| e.ordinal == o)
        .enumerate()
        .map(|(f, (e, _))| (which, f as u32, e.stored))
        .collect();
    let done = early.len() as u32;
    order.sink(early, &mut sink)?;
    let mut wanted = wanted_frames(rec, which);
    wanted.retain(|w| w.2 >= done);
    if wanted.is_empty() {
        return check_complete(import, which, &order);
    }
    let t = import
        .bag
        .topic(&topic)
        .ok_or_else(|| ImportError::Schema {
            topic: topic.clone(),
            reason: "vanished".into(),
        })?;
    let mut reader = FrameReader::new(t)?;
    // `&mut`: a `.db3` bag's connection may move to another thread but not be shared.
    let bag = &mut import.bag;
    // Three stages at once, a batch apart: the reading of the bag on a thread of its own, the
    // conversion of the batch before on rayon's workers, and the sink of the one before
    // that here. The channels hold one batch each, which bounds the frames in memory.
    std::thread::scope(|s| -> Result<(), ImportError> {
        let (to_convert, read) = std::sync::mpsc::sync_channel::<Vec<ReadFrame>>(1);
        let (to_sink, converted) = std::sync::mpsc::sync_channel::<Vec<Converted>>(1);
        s.spawn(move || {
            for batch in read {
                let done = batch
                    .into_par_iter()
                    .map(|(r, f, frame)| (r, f, encoding.store(&frame)))
                    .collect();
                if to_sink.send(done).is_err() {
                    break;
                }
            }
        });
        let reading = s.spawn(move || -> Result<(), ImportError> {
            let mut batch = Vec::with_capacity(FRAME_BATCH);
            let mut ordinal = 0u64;
            let mut next = 0usize;
            bag.read(
                &Filter::topics([topic.clone()]),
                |m| -> Result<Flow, ImportError> {
                    let this = ordinal;
                    ordinal += 1;
                    while next < wanted.len() && wanted[next].0 == this {
                        let (_, r, f) = wanted[next];
                        next += 1;
                        batch.push((r, f, reader.read(&m)?));
                    }
                    // A failed send: the sink stopped with an error, which it reports.
                    if batch.len() >= FRAME_BATCH
                        && to_convert.send(std::mem::take(&mut batch)).is_err()
                    {
                        return Ok(Flow::Stop);
                    }
                    Ok(if next >= wanted.len() {
                        Flow::Stop
                    } else {
                        Flow::Continue
                    })
                },
            )?;
            let _ = to_convert.send(batch);
            Ok(())
        });
        for batch in converted {
            order.sink(batch, &mut sink)?;
        }
        reading
            .join()
            .unwrap_or_else(|panic| std::panic::resume_unwind(panic))
    })?;
    check_complete(import, which, &order)
}

/// The frames recording `which` keeps, as (ordinal, recording, frame), by ordinal.
fn wanted_frames(rec: &Recording, which: usize) -> Vec<(u64, usize, u32)> {
    let mut wanted: Vec<(u64, usize, u32)> = rec
        .frame_ordinals
        .iter()
        .enumerate()
        .map(|(f, &o)| (o, which, f as u32))
        .collect();
    wanted.sort();
    wanted
}

/// Reads camera messages of one topic into [`RecordedFrame`]s.
struct FrameReader {
    projection: Projection,
    out: crate::bag::Extracted,
    compressed: bool,
}

impl FrameReader {
    fn new(t: &crate::bag::Topic) -> Result<Self, ImportError> {
        let topic = &t.name;
        let plan = t.decoder.as_ref().map_err(|e| ImportError::Schema {
            topic: topic.to_string(),
            reason: e.clone(),
        })?;
        let compressed = t.type_name.ends_with("CompressedImage");
        let fields = if compressed {
            COMPRESSED_IMAGE_FIELDS
        } else {
            RAW_IMAGE_FIELDS
        };
        let projection = Projection::new(plan, fields).map_err(|e| ImportError::Schema {
            topic: topic.to_string(),
            reason: e.to_string(),
        })?;
        let out = projection.output();
        Ok(FrameReader {
            projection,
            out,
            compressed,
        })
    }

    fn read(&mut self, m: &crate::bag::Message<'_>) -> Result<RecordedFrame, ImportError> {
        self.projection
            .extract(m.data, &mut self.out)
            .map_err(|e| ImportError::Bag(m.error(e)))?;
        let out = &self.out;
        let text = |i: usize| {
            out.texts(i, m.data)
                .next()
                .map(|b| String::from_utf8_lossy(b).into_owned())
                .unwrap_or_default()
        };
        Ok(if self.compressed {
            RecordedFrame::Compressed {
                format: text(0),
                data: out.blobs(1, m.data).next().unwrap_or(&[]).to_vec(),
            }
        } else {
            let int = |i: usize| out.ints(i).first().copied().unwrap_or(0) as u32;
            RecordedFrame::Raw {
                encoding: text(0),
                width: int(1),
                height: int(2),
                step: int(3),
                data: out.blobs(4, m.data).next().unwrap_or(&[]).to_vec(),
            }
        })
    }
}

/// Converted frames handed on in frame order.
struct InOrder {
    /// Per recording: converted frames waiting for their predecessors (reordered frames).
    pending: Vec<std::collections::BTreeMap<u32, Vec<u8>>>,
    /// Per recording: the next frame index the sink gets.
    expected: Vec<u32>,
    /// The camera size of the first frame converted.
    camera_size: Option<(u32, u32)>,
}

impl InOrder {
    fn new(recordings: usize) -> Self {
        InOrder {
            pending: vec![Default::default(); recordings],
            expected: vec![0; recordings],
            camera_size: None,
        }
    }

    /// Hands `sink` every frame of `batch` whose predecessors it has had.
    fn sink(
        &mut self,
        batch: Vec<Converted>,
        sink: &mut impl FnMut(u32, &[u8]) -> Result<(), ImportError>,
    ) -> Result<(), ImportError> {
        for (r, f, c) in batch {
            let (bytes, size) = c?;
            self.camera_size.get_or_insert(size);
            self.pending[r].insert(f, bytes);
            while let Some(bytes) = self.pending[r].remove(&self.expected[r]) {
                sink(self.expected[r], &bytes)?;
                self.expected[r] += 1;
            }
        }
        Ok(())
    }
}

/// Fails unless recording `which` got every frame it keeps; fills in its camera size.
fn check_complete(
    import: &mut BagImport,
    which: usize,
    order: &InOrder,
) -> Result<(), ImportError> {
    for (r, rec) in import
        .recordings
        .iter_mut()
        .enumerate()
        .filter(|(r, _)| *r == which)
    {
        if order.expected[r] as usize != rec.frame_ordinals.len() {
            return Err(ImportError::FramesMissing {
                recording: rec.meta.name.clone(),
                found: order.expected[r] as u64,
                expected: rec.frame_ordinals.len(),
            });
        }
        if rec.meta.camera_size.is_none() {
            rec.meta.camera_size = order.camera_size;
        }
    }
    Ok(())
}
