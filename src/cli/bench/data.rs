//! `soccerdata bench read|import|windows`: the data path's figures, reported, never asserted.

use std::fmt;
use std::path::Path;
use std::time::Instant;

use soccerdata::bag::{Bag, BagError, Extracted, Filter, Flow, McapFile, Projection};

/// One measured pass over a bag.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Pass {
    pub name: String,
    pub seconds: f64,
    pub messages: u64,
    pub mb_per_s: f64,
    pub messages_per_s: f64,
}

#[derive(Debug, Clone, serde::Serialize)]
pub struct ReadFigures {
    pub bag: String,
    pub bytes: u64,
    pub passes: Vec<Pass>,
}

impl fmt::Display for ReadFigures {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "{} ({:.1} MB), best of the repeats:",
            self.bag,
            self.bytes as f64 / 1e6
        )?;
        for p in &self.passes {
            writeln!(
                f,
                "  {:<28} {:>8.3} s  {:>9} msgs  {:>9.1} MB/s  {:>12.0} msgs/s",
                p.name, p.seconds, p.messages, p.mb_per_s, p.messages_per_s
            )?;
        }
        Ok(())
    }
}

fn best(
    repeat: u32,
    bytes: u64,
    name: &str,
    mut run: impl FnMut() -> Result<u64, BagError>,
) -> Result<Pass, BagError> {
    let mut best = f64::INFINITY;
    let mut messages = 0;
    for _ in 0..repeat.max(1) {
        let t = Instant::now();
        messages = run()?;
        best = best.min(t.elapsed().as_secs_f64());
    }
    Ok(Pass {
        name: name.to_string(),
        seconds: best,
        messages,
        mb_per_s: bytes as f64 / 1e6 / best,
        messages_per_s: messages as f64 / best,
    })
}

/// Bare scan (every chunk decompressed, nothing decoded) next to the tree decoder and the
/// projection fast path, over the same file in one run.
pub fn read(path: &Path, repeat: u32) -> Result<ReadFigures, BagError> {
    let bag = Bag::open(path)?;
    let bytes = bag.size();
    let mut passes = Vec::new();
    let files: Vec<_> = bag.files().into_iter().map(Path::to_path_buf).collect();
    let mcaps: Vec<McapFile> = files
        .iter()
        .filter(|f| f.extension().is_none_or(|e| e != "db3"))
        .map(|f| McapFile::open(f))
        .collect::<Result<_, _>>()?;
    if !mcaps.is_empty() {
        passes.push(best(repeat, bytes, "bare scan (decompress only)", || {
            let mut n = 0;
            for m in &mcaps {
                m.walk(&mut |_, rec| {
                    if let mcap::records::Record::Message { data, .. } = rec {
                        std::hint::black_box(data.len());
                        n += 1;
                    }
                    Ok(Flow::Continue)
                })?;
            }
            Ok(n)
        })?);
    }
    passes.push(best(repeat, bytes, "decode to value tree", || {
        let mut n = 0;
        bag.read(&Filter::default(), |m| {
            std::hint::black_box(m.decode()?);
            n += 1;
            Ok::<_, BagError>(Flow::Continue)
        })?;
        Ok(n)
    })?);
    let projections: Vec<Option<Projection>> = bag
        .topics()
        .iter()
        .map(|t| {
            let plan = t.decoder.as_ref().ok()?;
            Projection::new(plan, soccerdata::import::projected_fields(&t.type_name)?).ok()
        })
        .collect();
    let mut outs: Vec<Extracted> = projections
        .iter()
        .map(|p| p.as_ref().map(Projection::output).unwrap_or_default())
        .collect();
    passes.push(best(repeat, bytes, "projection (import fields)", || {
        let mut n = 0;
        bag.read(&Filter::default(), |m| {
            let i = bag
                .topics()
                .iter()
                .position(|t| std::ptr::eq(t, m.topic))
                .unwrap_or(0);
            if let Some(p) = &projections[i] {
                p.extract(m.data, &mut outs[i]).map_err(|e| m.error(e))?;
            }
            n += 1;
            Ok::<_, BagError>(Flow::Continue)
        })?;
        Ok(n)
    })?);
    if let Some(t) = bag
        .topics()
        .iter()
        .find(|t| t.type_name.ends_with("JointState"))
    {
        let plan = t.decoder.as_ref().map_err(|e| BagError::Schema {
            type_name: t.type_name.clone(),
            reason: e.clone(),
        })?;
        let p = Projection::new(plan, &["name", "position"])?;
        let mut out = p.output();
        let mut payloads = Vec::new();
        bag.read(&Filter::topics([t.name.clone()]), |m| {
            payloads.push(m.data.to_vec());
            Ok::<_, BagError>(Flow::Continue)
        })?;
        let size: u64 = payloads.iter().map(|p| p.len() as u64).sum();
        let rounds = (2_000_000 / payloads.len().max(1)).max(1);
        passes.push(best(
            repeat,
            size * rounds as u64,
            "JointState projection (in memory)",
            || {
                for _ in 0..rounds {
                    for d in &payloads {
                        p.extract(d, &mut out).map_err(|e| BagError::Schema {
                            type_name: "sensor_msgs/JointState".into(),
                            reason: e.to_string(),
                        })?;
                        std::hint::black_box(out.floats(1));
                    }
                }
                Ok((payloads.len() * rounds) as u64)
            },
        )?);
    }
    Ok(ReadFigures {
        bag: path.display().to_string(),
        bytes,
        passes,
    })
}

/// One import run, in a child process so its peak memory is its own.
#[derive(Debug, Clone, serde::Serialize)]
pub struct ImportRun {
    pub format: String,
    pub seconds: f64,
    pub mb_per_s: f64,
    pub seconds_per_recorded_minute: f64,
    pub peak_rss_mb: f64,
    pub output_mb: f64,
}

#[derive(Debug, Clone, serde::Serialize)]
pub struct ImportFigures {
    pub bag: String,
    pub bag_mb: f64,
    pub recorded_s: f64,
    pub bare_scan_s: f64,
    /// Which JPEG encoder this build has (libjpeg when the build found it).
    pub jpeg_encoder: &'static str,
    pub runs: Vec<ImportRun>,
}

impl fmt::Display for ImportFigures {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "{} ({:.1} MB, {:.1} s recorded); bare scan {:.3} s ({:.0} MB/s); JPEG by {}",
            self.bag,
            self.bag_mb,
            self.recorded_s,
            self.bare_scan_s,
            self.bag_mb / self.bare_scan_s,
            self.jpeg_encoder
        )?;
        for r in &self.runs {
            writeln!(
                f,
                "  import to {:<8} {:>7.3} s  {:>8.1} MB/s  {:>6.3} s per recorded minute  peak RSS {:>7.1} MB  output {:>8.1} MB",
                r.format, r.seconds, r.mb_per_s, r.seconds_per_recorded_minute, r.peak_rss_mb, r.output_mb
            )?;
        }
        Ok(())
    }
}

/// Runs `soccerdata import` on `bag` per format in a child process (best of `repeat`), next
/// to a bare scan of the same file.
pub fn import(
    exe: &Path,
    bag_path: &Path,
    profile: &str,
    repeat: u32,
    scratch: &Path,
) -> Result<ImportFigures, BagError> {
    let bag = Bag::open(bag_path)?;
    let (start, end) = bag.time_range().unwrap_or((0, 0));
    let recorded_s = (end - start) as f64 / 1e9;
    let bag_mb = bag.size() as f64 / 1e6;
    let files: Vec<_> = bag.files().into_iter().map(Path::to_path_buf).collect();
    let scan = best(repeat, bag.size(), "scan", || {
        let mut n = 0;
        for f in &files {
            McapFile::open(f)?.walk(&mut |_, rec| {
                if let mcap::records::Record::Message { .. } = rec {
                    n += 1;
                }
                Ok(Flow::Continue)
            })?;
        }
        Ok(n)
    })?;
    let mut runs = Vec::new();
    for format in ["parquet", "sqlite"] {
        let mut best_run: Option<ImportRun> = None;
        for _ in 0..repeat.max(1) {
            let out = scratch.join(format!("bench-{format}"));
            let _ = std::fs::remove_dir_all(&out);
            let _ = std::fs::remove_file(&out);
            let t = Instant::now();
            let child = std::process::Command::new(exe)
                .args(["import", "--profile", profile, "--format", format, "-o"])
                .arg(&out)
                .arg(bag_path)
                .stdout(std::process::Stdio::null())
                .spawn()
                .map_err(|source| BagError::Io {
                    path: exe.to_path_buf(),
                    source,
                })?;
            let (status, rss_kb) = wait_with_rusage(child.id() as i32);
            let seconds = t.elapsed().as_secs_f64();
            if status != 0 {
                return Err(BagError::Metadata {
                    path: bag_path.to_path_buf(),
                    reason: format!("import to {format} exited {status}"),
                });
            }
            let run = ImportRun {
                format: format.to_string(),
                seconds,
                mb_per_s: bag_mb / seconds,
                seconds_per_recorded_minute: seconds / (recorded_s / 60.0),
                peak_rss_mb: rss_kb as f64 / 1024.0,
                output_mb: soccerdata::bag::disk_size(&out) as f64 / 1e6,
            };
            if best_run.as_ref().is_none_or(|b| run.seconds < b.seconds) {
                best_run = Some(run);
            }
        }
        runs.extend(best_run);
    }
    Ok(ImportFigures {
        bag: bag_path.display().to_string(),
        bag_mb,
        recorded_s,
        bare_scan_s: scan.seconds,
        jpeg_encoder: soccerdata::frame::JpegEncoder::best().name(),
        runs,
    })
}

/// Waits for a child and returns its exit status and peak resident set (KiB).
fn wait_with_rusage(pid: i32) -> (i32, i64) {
    let mut status = 0;
    // SAFETY: plain libc call on a child we spawned; the struct is fully written by wait4.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    let r = unsafe { libc::wait4(pid, &mut status, 0, &mut usage) };
    if r < 0 {
        return (-1, 0);
    }
    let code = if libc::WIFEXITED(status) {
        libc::WEXITSTATUS(status)
    } else {
        -1
    };
    (code, usage.ru_maxrss)
}

/// Windows per second for one configuration.
#[derive(Debug, Clone, serde::Serialize)]
pub struct WindowRun {
    pub name: String,
    pub threads: usize,
    pub windows: usize,
    pub seconds: f64,
    pub windows_per_s: f64,
}

#[derive(Debug, Clone, serde::Serialize)]
pub struct WindowFigures {
    pub dataset: String,
    pub recorded_minutes: f64,
    pub windows_in_dataset: usize,
    /// `Dataset::open` (the manifest and every recording's ticks), and the window index
    /// without images built on it, each with the process's resident memory after it:
    /// what a training run pays before its first batch.
    pub open_seconds: f64,
    pub resident_mb_after_open: f64,
    pub index_seconds: f64,
    pub resident_mb_after_index: f64,
    pub runs: Vec<WindowRun>,
}

/// This process's resident memory now (MB), from `/proc/self/statm`; 0 where there is none.
fn resident_mb() -> f64 {
    let pages: f64 = std::fs::read_to_string("/proc/self/statm")
        .ok()
        .and_then(|s| s.split_whitespace().nth(1)?.parse().ok())
        .unwrap_or(0.0);
    // SAFETY: sysconf only reads a configuration value.
    let page = unsafe { libc::sysconf(libc::_SC_PAGESIZE) } as f64;
    pages * page / 1e6
}

impl fmt::Display for WindowFigures {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "{} ({:.1} recorded minutes, {} windows)",
            self.dataset, self.recorded_minutes, self.windows_in_dataset
        )?;
        writeln!(
            f,
            "  opened in {:.3} s ({:.0} MB resident), window index in {:.3} s ({:.0} MB resident)",
            self.open_seconds,
            self.resident_mb_after_open,
            self.index_seconds,
            self.resident_mb_after_index
        )?;
        for r in &self.runs {
            writeln!(
                f,
                "  {:<44} {} thread(s) {:>8} windows {:>8.3} s {:>12.0} windows/s",
                r.name, r.threads, r.windows, r.seconds, r.windows_per_s
            )?;
        }
        Ok(())
    }
}

/// Random windows served from `path`, without and with images, on one thread and on all.
pub fn windows(path: &Path, count: usize) -> anyhow::Result<WindowFigures> {
    use rayon::prelude::*;
    use soccerdata::window::{WindowSpec, Windows};
    let t = Instant::now();
    let ds = std::sync::Arc::new(soccerdata::store::Dataset::open(path)?);
    let (open_seconds, resident_mb_after_open) = (t.elapsed().as_secs_f64(), resident_mb());
    let t = Instant::now();
    let spec = WindowSpec {
        images: false,
        ..WindowSpec::default()
    };
    let index = Windows::new(ds.clone(), spec)?;
    let (index_seconds, resident_mb_after_index) = (t.elapsed().as_secs_f64(), resident_mb());
    drop(index);
    let minutes: f64 = ds
        .recordings()
        .iter()
        .map(|r| r.ticks.len() as f64 / soccerdata::recording::TICK_HZ / 60.0)
        .sum();
    let all = rayon::current_num_threads();
    let one = rayon::ThreadPoolBuilder::new().num_threads(1).build()?;
    let mut runs = Vec::new();
    let mut total = 0;
    for images in [false, true] {
        let w = Windows::new(
            ds.clone(),
            WindowSpec {
                images,
                ..WindowSpec::default()
            },
        )?;
        total = w.len();
        let n = if images {
            count.min(w.len()).min(4000)
        } else {
            count
        };
        let mut rng = soccerdata::rng::SplitMix(11);
        let picks: Vec<usize> = (0..n).map(|_| rng.below(w.len() as u64) as usize).collect();
        let label = if images {
            "with 10 images at 224x224"
        } else {
            "without images"
        };
        let mut time = |name: String,
                        threads: usize,
                        pool: Option<&rayon::ThreadPool>|
         -> Result<(), soccerdata::window::WindowError> {
            let t = Instant::now();
            let run = || {
                picks
                    .par_iter()
                    .map(|&k| w.get(k).map(|x| x.joint_state.len()))
                    .collect::<Result<Vec<_>, _>>()
            };
            match pool {
                Some(p) => p.install(run)?,
                None => run()?,
            };
            let s = t.elapsed().as_secs_f64();
            runs.push(WindowRun {
                name,
                threads,
                windows: n,
                seconds: s,
                windows_per_s: n as f64 / s,
            });
            Ok(())
        };
        if images {
            time(format!("{label}, cold (frames decoded)"), all, None)?;
            time(
                format!("{label}, warm (decoded-frame cache)"),
                1,
                Some(&one),
            )?;
            time(format!("{label}, warm (decoded-frame cache)"), all, None)?;
        } else {
            time(label.to_string(), 1, Some(&one))?;
            time(label.to_string(), all, None)?;
            let t = Instant::now();
            let mut done = 0;
            one.install(|| -> Result<(), soccerdata::window::WindowError> {
                for chunk in picks.chunks(64) {
                    done += w.batch(chunk)?.size;
                }
                Ok(())
            })?;
            let s = t.elapsed().as_secs_f64();
            runs.push(WindowRun {
                name: format!("{label}, stacked in batches of 64"),
                threads: 1,
                windows: done,
                seconds: s,
                windows_per_s: done as f64 / s,
            });
        }
    }
    Ok(WindowFigures {
        dataset: path.display().to_string(),
        recorded_minutes: minutes,
        windows_in_dataset: total,
        open_seconds,
        resident_mb_after_open,
        index_seconds,
        resident_mb_after_index,
        runs,
    })
}
