//! Importing many bags into one dataset: in parallel, each bag atomic, failures named and
//! the rest imported; with progress bars on stderr.

use std::path::{Path, PathBuf};

use indicatif::{MultiProgress, ProgressBar, ProgressStyle};
use serde::Serialize;

use super::{frames, hash_while, BagImport, ImportError, ImportOptions, ImportProfile};
use crate::bag::{Bag, OpenOptions};
use crate::recording::ImportReport;
use crate::store::{DatasetWriter, RecordingWriter};

/// What became of one bag.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum ImportStatus {
    Imported,
    /// Its content is already in the dataset.
    Skipped,
    Failed,
}

/// What happened to one bag.
#[derive(Debug, Clone, Serialize)]
pub struct BagOutcome {
    pub bag: PathBuf,
    pub status: ImportStatus,
    pub recordings: Vec<RecordingOutcome>,
    /// Why it failed, or which recording already holds it.
    pub reason: Option<String>,
}

#[derive(Debug, Clone, Serialize)]
pub struct RecordingOutcome {
    pub name: String,
    pub ticks: usize,
    pub frames: usize,
    pub report: ImportReport,
}

/// Splits a list of bags across `n` independent jobs: job `k` (1-based) takes every n-th.
pub fn shard(bags: &[PathBuf], k: usize, n: usize) -> Vec<PathBuf> {
    let mut sorted = bags.to_vec();
    sorted.sort();
    sorted
        .into_iter()
        .enumerate()
        .filter(|(i, _)| i % n == k - 1)
        .map(|(_, b)| b)
        .collect()
}

fn style(template: &str) -> ProgressStyle {
    ProgressStyle::with_template(template).unwrap_or_else(|_| ProgressStyle::default_bar())
}

/// Imports every bag into `store`; never stops at a failed bag.
pub fn import_all(
    bags: &[PathBuf],
    profile: &ImportProfile,
    options: &ImportOptions,
    store: &dyn DatasetWriter,
    force: bool,
    progress: &MultiProgress,
) -> Vec<BagOutcome> {
    let total_bytes: u64 = bags.iter().map(|b| crate::bag::disk_size(b)).sum();
    let overall = progress.add(ProgressBar::new(total_bytes));
    overall.set_style(style(
        "{prefix:>8} [{bar:30}] {bytes}/{total_bytes} {bytes_per_sec} {msg}",
    ));
    overall.set_prefix("import");
    let options = &ImportOptions {
        tick_spool: Some(store.spool_dir()),
        ..options.clone()
    };
    // Bags run on plain threads (not rayon's): a bag waiting for the SQLite writer's lock
    // must never sit on a rayon worker that another bag's frame conversion needs.
    let jobs = std::thread::available_parallelism()
        .map_or(1, |n| n.get())
        .min(bags.len().max(1));
    let next = std::sync::atomic::AtomicUsize::new(0);
    let results = std::sync::Mutex::new(Vec::new());
    std::thread::scope(|scope| {
        for _ in 0..jobs {
            scope.spawn(|| loop {
                let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                let Some(bag) = bags.get(i) else { break };
                let bar = progress.add(ProgressBar::new(0));
                bar.set_style(style("{prefix:>8} {msg}: opening"));
                bar.set_prefix("bag");
                bar.set_message(bag.display().to_string());
                let outcome = import_one(bag, profile, options, store, force, &bar);
                bar.finish_and_clear();
                overall.inc(crate::bag::disk_size(bag));
                results
                    .lock()
                    .unwrap_or_else(|p| p.into_inner())
                    .push((i, outcome));
            });
        }
    });
    overall.finish_and_clear();
    let mut results = results.into_inner().unwrap_or_else(|p| p.into_inner());
    results.sort_by_key(|(i, _)| *i);
    results.into_iter().map(|(_, o)| o).collect()
}

fn import_one(
    path: &Path,
    profile: &ImportProfile,
    options: &ImportOptions,
    store: &dyn DatasetWriter,
    force: bool,
    bar: &ProgressBar,
) -> BagOutcome {
    let fail = |e: ImportError| BagOutcome {
        bag: path.to_path_buf(),
        status: ImportStatus::Failed,
        recordings: Vec::new(),
        reason: Some(e.to_string()),
    };
    let bag = match Bag::open_with(
        path,
        &OpenOptions {
            msg_paths: options.msg_paths.clone(),
        },
    ) {
        Ok(b) => b,
        Err(e) => return fail(e.into()),
    };
    // Pass one runs beside the content hash and the first frames' conversion; a bag
    // already imported has that work thrown away, which costs less than hashing first for
    // every bag.
    let files: Vec<PathBuf> = bag.files().into_iter().map(Path::to_path_buf).collect();
    let (told, kept) = std::sync::mpsc::channel();
    let encoding = store.frame_encoding();
    let pass_one_done = std::sync::atomic::AtomicBool::new(false);
    let ((hashed, read), early) = std::thread::scope(|s| {
        let early = s.spawn(|| {
            super::early::convert(path, profile, options, encoding, kept, &pass_one_done)
        });
        let started = std::time::Instant::now();
        let read = hash_while(&files, || read_bag(bag, profile, options, told, bar));
        tracing::debug!(seconds = started.elapsed().as_secs_f64(), "pass one");
        pass_one_done.store(true, std::sync::atomic::Ordering::Relaxed);
        let early = early
            .join()
            .unwrap_or_else(|panic| std::panic::resume_unwind(panic));
        (read, early)
    });
    let (hash, bytes) = match hashed {
        Ok(h) => h,
        Err(e) => return fail(e.into()),
    };
    if !force {
        let known = match store.imported(&hash) {
            Ok(known) => known,
            Err(e) => return fail(e.into()),
        };
        if let Some(name) = known {
            return BagOutcome {
                bag: path.to_path_buf(),
                status: ImportStatus::Skipped,
                recordings: Vec::new(),
                reason: Some(format!(
                    "already imported as {name} (same content; --force re-imports)"
                )),
            };
        }
    }
    let mut import = match read {
        Ok(import) => import,
        Err(e) => return fail(e),
    };
    import.converted_early(early);
    import.identify(&hash, bytes);
    match write_bag(import, store, force, bar) {
        Ok(recordings) => BagOutcome {
            bag: path.to_path_buf(),
            status: ImportStatus::Imported,
            recordings,
            reason: None,
        },
        Err(e) => fail(e),
    }
}

/// Pass one, counting messages on the bag's own bar, telling `first_frames` the first
/// segment's kept frames.
fn read_bag(
    bag: Bag,
    profile: &ImportProfile,
    options: &ImportOptions,
    first_frames: std::sync::mpsc::Sender<u64>,
    bar: &ProgressBar,
) -> Result<BagImport, ImportError> {
    bar.set_style(style("{prefix:>8} {msg} [{bar:20}] {pos}/{len} messages"));
    bar.set_length(bag.topics().iter().map(|t| t.count).sum());
    BagImport::read(
        bag,
        profile,
        options,
        &mut |n| bar.set_position(n),
        Some(first_frames),
    )
}

/// Pass two, counting frames on the bag's bar, and each recording committed.
fn write_bag(
    mut import: BagImport,
    store: &dyn DatasetWriter,
    force: bool,
    bar: &ProgressBar,
) -> Result<Vec<RecordingOutcome>, ImportError> {
    bar.set_style(style("{prefix:>8} {msg} [{bar:20}] {pos}/{len} frames"));
    bar.set_position(0);
    for e in &import.failed_segments {
        for r in &mut import.recordings {
            r.meta
                .report
                .warnings
                .push(format!("another segment was not imported: {e}"));
        }
    }
    bar.set_length(
        import
            .recordings
            .iter()
            .map(|r| r.frame_ordinals.len() as u64)
            .sum(),
    );
    let encoding = store.frame_encoding();
    let mut out = Vec::new();
    // One recording at a time: a store may allow one open recording (SQLite's transaction).
    for r in 0..import.recordings.len() {
        // Only the first segment may replace an earlier import of this bag.
        let mut writer: Box<dyn RecordingWriter + '_> =
            store.begin(&import.recordings[r], force && r == 0)?;
        frames(&mut import, r, encoding, |f, bytes| {
            bar.inc(1);
            writer.write_frame(f, bytes).map_err(ImportError::from)
        })?;
        let rec = &import.recordings[r];
        writer.commit(rec, import.ticks(r))?;
        out.push(RecordingOutcome {
            name: rec.meta.name.clone(),
            ticks: import.ticks(r).len(),
            frames: rec.frame_times_ns.len(),
            report: rec.meta.report.clone(),
        });
    }
    Ok(out)
}
