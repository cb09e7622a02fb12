//! A dataset exported as a LeRobotDataset v3.0 (`docs/lerobot.md`): one episode per
//! recording at the 50 Hz tick rate, the joint states as `observation.state`, the commands
//! as `action`, orientation, roll and pitch, the game state (and a task per game state),
//! and the camera as an H.264 MP4 whose frame at each row is the newest kept frame at or
//! before that row's tick, as our windows see it (black before the first).
//!
//! Written into a hidden folder beside the target and renamed into place at the end: a
//! killed export leaves no half dataset where LeRobot would load it, and `--force` replaces
//! an old export only once the new one is whole.

mod features;
mod stats;
mod tables;
mod video;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use rayon::prelude::*;

pub use features::{game_state_code, task, CAMERA, CODEBASE_VERSION, GAME_STATES};
pub use stats::FeatureStats;
pub use video::VideoOptions;

use crate::frame::{resize, STORED_SIZE};
use crate::recording::{Recording, TICK_HZ};
use crate::store::{sync_dir, write_atomic, Dataset, StoreError};
use features::{Column, Video};
use tables::{DataFiles, Episode, Rows, VideoSpan};
use video::{EncodedRun, RunEncoder, VideoFiles};

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum LeRobotError {
    /// Reading the dataset, or writing a file of the export (I/O, Parquet, Arrow).
    #[error(transparent)]
    Store(#[from] StoreError),
    #[error(
        "{path} is not empty: export into a new or empty directory, or replace it with --force"
    )]
    NotEmpty { path: PathBuf },
    #[error("{path}: {reason}")]
    Invalid { path: PathBuf, reason: String },
}

impl LeRobotError {
    pub(crate) fn io(path: &Path) -> impl FnOnce(std::io::Error) -> LeRobotError + '_ {
        move |source| StoreError::io(path)(source).into()
    }
}

/// How to export.
#[derive(Debug, Clone, Default)]
pub struct ExportOptions {
    /// Replace a non-empty target (only once the new export is complete).
    pub force: bool,
    pub video: VideoOptions,
}

/// What an export wrote.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ExportReport {
    pub path: PathBuf,
    pub episodes: usize,
    /// Data rows (50 Hz ticks); each has one video frame when there is a camera.
    pub frames: u64,
    /// Distinct camera frames shown, and rows before a recording's first frame (black).
    pub camera_frames: u64,
    pub black_frames: u64,
    pub tasks: usize,
    pub video: Option<String>,
    pub data_bytes: u64,
    pub video_bytes: u64,
    pub meta_bytes: u64,
    pub seconds: f64,
    /// Recordings left out, with why.
    pub skipped: Vec<String>,
}

impl ExportReport {
    pub fn bytes(&self) -> u64 {
        self.data_bytes + self.video_bytes + self.meta_bytes
    }
}

/// Exports `ds` to `out` as a LeRobotDataset; `progress` counts rows.
pub fn export(
    ds: &Dataset,
    out: &Path,
    options: &ExportOptions,
    progress: &indicatif::ProgressBar,
) -> Result<ExportReport, LeRobotError> {
    let started = Instant::now();
    check_target(out, options.force)?;
    let partial = sibling(out, "partial");
    if partial.exists() {
        std::fs::remove_dir_all(&partial).map_err(LeRobotError::io(&partial))?;
    }
    std::fs::create_dir_all(&partial).map_err(LeRobotError::io(&partial))?;
    let result = write_export(ds, &partial, options, progress);
    let mut report = match result {
        Ok(r) => r,
        Err(e) => {
            // Nothing half-written stays behind (a kill leaves the hidden folder, which the
            // next export clears).
            let _ = std::fs::remove_dir_all(&partial);
            return Err(e);
        }
    };
    replace(&partial, out)?;
    report.path = out.to_path_buf();
    report.seconds = started.elapsed().as_secs_f64();
    Ok(report)
}

/// Refuses a non-empty target unless forced.
fn check_target(out: &Path, force: bool) -> Result<(), LeRobotError> {
    let empty = match std::fs::read_dir(out) {
        Ok(mut entries) => entries.next().is_none(),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => true,
        // A file, or unreadable: not somewhere to export into without --force.
        Err(_) => false,
    };
    if !empty && !force {
        return Err(LeRobotError::NotEmpty {
            path: out.to_path_buf(),
        });
    }
    Ok(())
}

/// `.<name>.<what>` beside `out`.
fn sibling(out: &Path, what: &str) -> PathBuf {
    let name = out
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "lerobot".into());
    out.with_file_name(format!(".{name}.{what}"))
}

/// Puts the finished export at `out`. An old one is swapped out in one atomic exchange
/// (Linux's `renameat2`), so `out` always holds a whole export; where the filesystem cannot
/// exchange, the old one moves aside first. The old one is removed only after.
fn replace(partial: &Path, out: &Path) -> Result<(), LeRobotError> {
    let parent = out
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    crate::faults::point("lerobot-publish");
    let old = match std::fs::symlink_metadata(out) {
        Err(_) => {
            std::fs::rename(partial, out).map_err(LeRobotError::io(out))?;
            None
        }
        Ok(_) if exchange(partial, out).is_ok() => Some(partial.to_path_buf()),
        Ok(_) => {
            let old = sibling(out, "old");
            if old.exists() {
                std::fs::remove_dir_all(&old).map_err(LeRobotError::io(&old))?;
            }
            std::fs::rename(out, &old).map_err(LeRobotError::io(out))?;
            std::fs::rename(partial, out).map_err(LeRobotError::io(out))?;
            Some(old)
        }
    };
    sync_dir(parent)?;
    if let Some(old) = old {
        if old.is_dir() {
            std::fs::remove_dir_all(&old).map_err(LeRobotError::io(&old))?;
        } else {
            std::fs::remove_file(&old).map_err(LeRobotError::io(&old))?;
        }
    }
    Ok(())
}

/// Swaps two paths atomically.
#[cfg(target_os = "linux")]
fn exchange(a: &Path, b: &Path) -> std::io::Result<()> {
    use std::os::unix::ffi::OsStrExt;
    let c =
        |p: &Path| std::ffi::CString::new(p.as_os_str().as_bytes()).map_err(std::io::Error::other);
    let (a, b) = (c(a)?, c(b)?);
    // SAFETY: two valid NUL-terminated paths; renameat2 reads them and touches nothing else.
    let rc = unsafe {
        libc::renameat2(
            libc::AT_FDCWD,
            a.as_ptr(),
            libc::AT_FDCWD,
            b.as_ptr(),
            libc::RENAME_EXCHANGE,
        )
    };
    if rc == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}

#[cfg(not(target_os = "linux"))]
fn exchange(_a: &Path, _b: &Path) -> std::io::Result<()> {
    Err(std::io::Error::from(std::io::ErrorKind::Unsupported))
}

/// One recording's place in the export.
struct Plan<'a> {
    recording: usize,
    rec: &'a Recording,
    episode: u64,
    /// The index of its first row in the whole export.
    first_row: u64,
}

fn write_export(
    ds: &Dataset,
    root: &Path,
    options: &ExportOptions,
    progress: &indicatif::ProgressBar,
) -> Result<ExportReport, LeRobotError> {
    let fps = TICK_HZ as u32;
    let mut skipped = Vec::new();
    let mut plans = Vec::new();
    let mut rows_total = 0u64;
    for (r, rec) in ds.recordings().iter().enumerate() {
        if rec.ticks.is_empty() {
            skipped.push(format!("{}: no ticks", rec.meta.name));
            continue;
        }
        plans.push(Plan {
            recording: r,
            rec,
            episode: plans.len() as u64,
            first_row: rows_total,
        });
        rows_total += rec.ticks.len() as u64;
    }
    if plans.is_empty() {
        return Err(LeRobotError::Invalid {
            path: ds.path().to_path_buf(),
            reason: "no recording with ticks to export".into(),
        });
    }
    let camera = plans.iter().any(|p| !p.rec.frame_times_ns.is_empty());
    let video = camera.then_some(Video {
        width: STORED_SIZE,
        height: STORED_SIZE,
    });
    progress.set_length(rows_total);

    // The camera: runs of whole groups of pictures (every episode's, all at once) encoded
    // in parallel into spools, with the pixel counts of LeRobot's sampled rows.
    let encoded: Vec<Option<CameraRows>> = match video {
        None => plans.iter().map(|_| None).collect(),
        Some(v) => {
            let run_rows = (RUN_ROWS / options.video.gop.max(1) as usize).max(1)
                * options.video.gop.max(1) as usize;
            let runs: Vec<(usize, std::ops::Range<usize>)> = plans
                .iter()
                .enumerate()
                .flat_map(|(p, plan)| {
                    let n = plan.rec.ticks.len();
                    (0..n)
                        .step_by(run_rows)
                        .map(move |start| (p, start..(start + run_rows).min(n)))
                })
                .collect();
            let done: Vec<(usize, CameraRows)> = runs
                .par_iter()
                .map(|(p, rows)| {
                    encode_rows(
                        ds,
                        &plans[*p],
                        rows.clone(),
                        root,
                        v,
                        fps,
                        options.video,
                        progress,
                    )
                    .map(|c| (*p, c))
                })
                .collect::<Result<_, _>>()?;
            let mut per_plan: Vec<Option<CameraRows>> = plans.iter().map(|_| None).collect();
            for (p, c) in done {
                match &mut per_plan[p] {
                    Some(all) => all.join(c),
                    slot => *slot = Some(c),
                }
            }
            per_plan
        }
    };

    // Tasks by first appearance, then the rows and their statistics, episode by episode.
    let mut tasks: Vec<String> = Vec::new();
    let mut task_index: BTreeMap<String, usize> = BTreeMap::new();
    let mut data = DataFiles::new(root);
    let mut videos = VideoFiles::new(root, CAMERA, fps, features::VIDEO_FILE_MB << 20);
    let mut episodes = Vec::new();
    let (mut camera_frames, mut black_frames) = (0, 0);
    for (p, enc) in plans.iter().zip(encoded) {
        let t = &p.rec.ticks;
        let mut episode_tasks = Vec::new();
        let task_of: Vec<usize> = t
            .game_state
            .iter()
            .map(|g| {
                let s = task(*g);
                if !episode_tasks.contains(&s) {
                    episode_tasks.push(s.clone());
                }
                *task_index.entry(s.clone()).or_insert_with(|| {
                    tasks.push(s);
                    tasks.len() - 1
                })
            })
            .collect();
        let data_at = data.begin_episode(t.len() as u64)?;
        let mut rows = Rows::new();
        for (k, task_k) in task_of.iter().enumerate() {
            let mut row = |c: Column| match c {
                Column::State => rows.push(c, &t.joint_state[k].map(f32_as_f64)),
                Column::Action => rows.push(c, &t.joint_command[k].map(f32_as_f64)),
                Column::Orientation => rows.push(c, &t.orientation[k].map(f32_as_f64)),
                Column::RollPitch => rows.push(c, &[t.roll[k], t.pitch[k]].map(f32_as_f64)),
                Column::GameState => rows.push(c, &[game_state_code(t.game_state[k]) as f64]),
                // As LeRobot stamps a row: its frame index over fps, in float32.
                Column::Timestamp => rows.push(c, &[f32_as_f64(k as f64 / fps as f64)]),
                Column::FrameIndex => rows.push(c, &[k as f64]),
                Column::EpisodeIndex => rows.push(c, &[p.episode as f64]),
                Column::Index => rows.push(c, &[(p.first_row + k as u64) as f64]),
                Column::TaskIndex => rows.push(c, &[*task_k as f64]),
            };
            for c in Column::ALL {
                row(c);
            }
            if video.is_none() {
                progress.inc(1);
            }
        }
        data.write(&rows)?;
        data.end_episode()?;
        let mut stats: Vec<(String, FeatureStats, bool)> = Column::ALL
            .iter()
            .map(|c| {
                let s = FeatureStats::of(rows.column(*c), c.dims(), t.len() as u64);
                (c.key().to_string(), s, false)
            })
            .collect();
        let mut spans = Vec::new();
        if let Some(camera) = enc {
            camera_frames += p.rec.frames_until(t.time_ns[t.len() - 1]) as u64;
            black_frames += camera.black;
            let image_stats = FeatureStats::of_pixels(&camera.counts, camera.sampled);
            let (at, from, to) = videos.append(camera.runs)?;
            spans.push(VideoSpan {
                key: CAMERA.into(),
                at,
                from_timestamp: from,
                to_timestamp: to,
            });
            // The camera's statistics sit among the features as `info.json` orders them.
            stats.insert(features::CAMERA_AT, (CAMERA.into(), image_stats, true));
        }
        episodes.push(Episode {
            index: p.episode,
            tasks: episode_tasks,
            length: t.len() as u64,
            data_at,
            from_index: p.first_row,
            to_index: p.first_row + t.len() as u64,
            videos: spans,
            stats,
        });
    }
    data.close()?;
    videos.close()?;

    // meta/: the episodes, the tasks, the statistics of it all, and info.json last.
    let meta = root.join("meta");
    tables::write_episodes(
        &meta.join(features::chunked("episodes", 0, 0, "parquet")),
        &episodes,
    )?;
    tables::write_tasks(&meta.join("tasks.parquet"), &tasks)?;
    let mut all_stats = serde_json::Map::new();
    if let Some(first) = episodes.first() {
        for (f, (key, _, image)) in first.stats.iter().enumerate() {
            let parts: Vec<FeatureStats> = episodes.iter().map(|e| e.stats[f].1.clone()).collect();
            if let Some(s) = FeatureStats::aggregate(&parts) {
                all_stats.insert(key.clone(), s.to_json(*image));
            }
        }
    }
    let json = |v: &serde_json::Value| serde_json::to_vec_pretty(v).unwrap_or_default();
    write_atomic(
        &meta.join("stats.json"),
        &json(&serde_json::Value::Object(all_stats)),
    )?;
    let robot = plans[0].rec.meta.robot.clone();
    let info = features::info(&robot, fps, episodes.len(), rows_total, tasks.len(), video);
    write_atomic(&meta.join("info.json"), &json(&info))?;
    sync_tree(root)?;
    progress.finish_and_clear();
    Ok(ExportReport {
        path: root.to_path_buf(),
        episodes: episodes.len(),
        frames: rows_total,
        camera_frames,
        black_frames,
        tasks: tasks.len(),
        video: video.map(|_| "h264 (OpenH264), yuv420p, MP4".to_string()),
        data_bytes: data.bytes,
        video_bytes: videos.bytes,
        meta_bytes: dir_bytes(&meta)?,
        seconds: 0.0,
        skipped,
    })
}

/// A value as LeRobot holds it: rounded to float32.
fn f32_as_f64(v: f64) -> f64 {
    v as f32 as f64
}

/// Rows a video job encodes: 10 s, rounded to whole groups of pictures.
const RUN_ROWS: usize = 500;

/// An episode's camera rows encoded: its runs in order, the pixel counts of the rows LeRobot
/// samples for statistics, how many were sampled, and how many rows were black.
struct CameraRows {
    runs: Vec<EncodedRun>,
    counts: [[u64; 256]; 3],
    sampled: u64,
    black: u64,
}

impl CameraRows {
    /// Appends the next run of the same episode.
    fn join(&mut self, next: CameraRows) {
        self.runs.extend(next.runs);
        for (a, b) in self.counts.iter_mut().zip(next.counts) {
            for (x, y) in a.iter_mut().zip(b) {
                *x += y;
            }
        }
        self.sampled += next.sampled;
        self.black += next.black;
    }
}

/// Encodes the camera for `rows` of one episode: each row shows the newest kept frame at or
/// before its tick (black before the first), and the rows LeRobot's `sample_indices` picks
/// are counted for the image statistics.
#[allow(clippy::too_many_arguments)]
fn encode_rows(
    ds: &Dataset,
    p: &Plan<'_>,
    rows: std::ops::Range<usize>,
    root: &Path,
    v: Video,
    fps: u32,
    options: VideoOptions,
    progress: &indicatif::ProgressBar,
) -> Result<CameraRows, LeRobotError> {
    let spool = root.join(format!(".episode-{:06}-{:09}.h264", p.episode, rows.start));
    let mut enc = RunEncoder::create(&spool, v.width, v.height, fps, options)?;
    let ticks = &p.rec.ticks;
    let sampled: Vec<usize> = stats::sample_indices(ticks.len())
        .into_iter()
        .filter(|k| rows.contains(k))
        .collect();
    let stride = stats::image_stride(v.width, v.height);
    let mut camera = CameraRows {
        runs: Vec::new(),
        counts: [[0u64; 256]; 3],
        sampled: sampled.len() as u64,
        black: 0,
    };
    let black = vec![0u8; (v.width * v.height * 3) as usize];
    let mut shown: Option<(usize, Vec<u8>)> = None;
    let mut next_sample = 0;
    for k in rows {
        let seen = p.rec.frames_until(ticks.time_ns[k]);
        if seen > 0 && shown.as_ref().is_none_or(|(f, _)| *f != seen - 1) {
            let rgb = ds.frame_rgb(p.recording, (seen - 1) as u32)?;
            let rgb = if (rgb.width, rgb.height) == (v.width, v.height) {
                rgb
            } else {
                resize(&rgb, v.width, v.height)
            };
            shown = Some((seen - 1, rgb.data));
        }
        let px: &[u8] = match &shown {
            Some((_, px)) if seen > 0 => px,
            _ => {
                camera.black += 1;
                &black
            }
        };
        enc.push(px)?;
        // sample_indices may pick a row twice (rounding): it is counted each time.
        while next_sample < sampled.len() && sampled[next_sample] == k {
            count_pixels(px, v.width as usize, stride, &mut camera.counts);
            next_sample += 1;
        }
        progress.inc(1);
    }
    camera.runs.push(enc.finish()?);
    Ok(camera)
}

/// Adds every `stride`-th pixel of every `stride`-th row, as LeRobot's
/// `img[:, ::stride, ::stride]` samples a frame for its statistics.
fn count_pixels(rgb: &[u8], width: usize, stride: usize, counts: &mut [[u64; 256]; 3]) {
    for row in rgb.chunks_exact(width * 3).step_by(stride) {
        for px in row.chunks_exact(3).step_by(stride) {
            for (c, v) in px.iter().enumerate() {
                counts[c][*v as usize] += 1;
            }
        }
    }
}

/// Syncs every file and folder below `root`, so the final rename publishes durable data.
fn sync_tree(root: &Path) -> Result<(), LeRobotError> {
    for e in std::fs::read_dir(root).map_err(LeRobotError::io(root))? {
        let path = e.map_err(LeRobotError::io(root))?.path();
        if path.is_dir() {
            sync_tree(&path)?;
        }
    }
    Ok(sync_dir(root)?)
}

fn dir_bytes(dir: &Path) -> Result<u64, LeRobotError> {
    let mut n = 0;
    for e in std::fs::read_dir(dir).map_err(LeRobotError::io(dir))? {
        let e = e.map_err(LeRobotError::io(dir))?;
        let path = e.path();
        n += if path.is_dir() {
            dir_bytes(&path)?
        } else {
            e.metadata().map_err(LeRobotError::io(&path))?.len()
        };
    }
    Ok(n)
}
