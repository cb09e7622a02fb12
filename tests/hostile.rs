//! Crashes and bad input: a killed import leaves only whole recordings and a rerun finishes
//! the job; a batch with broken bags imports the rest; a reader never sees a partial one.

use crate::common;

use std::os::unix::process::ExitStatusExt;
use std::path::{Path, PathBuf};
use std::process::Command;

use common::{scratch, shared};
use soccerdata::recording::Recording;
use soccerdata::store::Dataset;
use soccerdata::synth::{self, ChunkCompression, Fixture, ImageKind};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_soccerdata"))
}

fn bags(dir: &Path, n: u64) -> Vec<PathBuf> {
    (0..n)
        .map(|i| {
            let mut a = Fixture::new(dir.join(format!("bag{i}.mcap")));
            a.duration = 2.0 + i as f64 * 0.5;
            a.images = ImageKind::Jpeg;
            a.seed = 20 + i;
            a.compression = ChunkCompression::Zstd;
            a.chunk_size = 64 * 1024;
            synth::write_fixture(&a).unwrap();
            a.output
        })
        .collect()
}

fn import(
    bags: &[PathBuf],
    out: &Path,
    format: &str,
    crash: Option<String>,
) -> std::process::ExitStatus {
    let mut c = bin();
    c.args(["import", "--profile", "bit-bots", "--format", format, "-o"])
        .arg(out)
        .args(bags);
    if let Some(at) = crash {
        c.env("SOCCERDATA_CRASH_AT", at);
    }
    c.output().unwrap().status
}

/// Name -> (ticks, frames) of every recording: what "the same content" means here.
fn content(path: &Path) -> Vec<(String, Recording, usize)> {
    let ds = Dataset::open(path).unwrap();
    let mut v: Vec<_> = ds
        .recordings()
        .iter()
        .map(|r| (r.meta.name.clone(), r.clone(), r.frame_times_ns.len()))
        .collect();
    v.sort_by(|a, b| a.0.cmp(&b.0));
    v
}

fn same(a: &Recording, b: &Recording) -> bool {
    a.ticks.time_ns == b.ticks.time_ns
        && a.frame_times_ns == b.frame_times_ns
        && a.ticks
            .joint_command
            .iter()
            .zip(&b.ticks.joint_command)
            .all(|(x, y)| x.iter().zip(y).all(|(p, q)| (p - q).abs() < 1e-12))
}

#[test]
fn a_killed_import_keeps_whole_recordings_and_a_rerun_completes_it() {
    let dir = scratch("hostile_kill");
    let bags = bags(&dir, 3);
    for format in ["parquet", "sqlite"] {
        let reference = dir.join(format!("ref-{format}"));
        assert!(import(&bags, &reference, format, None).success());
        let want = content(&reference);
        assert_eq!(want.len(), 3);
        let mut rng = soccerdata::rng::SplitMix(99);
        let mut killed = 0;
        let points = [
            "*",
            "*",
            "*",
            "frame",
            "files-written",
            "renamed",
            "before-rename",
            "before-commit",
        ];
        for (i, point) in points.iter().enumerate() {
            let n = 1 + rng.below(if *point == "*" || *point == "frame" {
                90
            } else {
                3
            });
            let out = dir.join(format!("kill-{format}-{i}"));
            let status = import(&bags, &out, format, Some(format!("{point}:{n}")));
            if status.signal() == Some(9) {
                killed += 1;
            } else {
                assert!(status.success(), "{format} {point}:{n}: {status:?}");
            }
            // Whatever is there opens and holds only whole recordings.
            if out.exists() && soccerdata::store::Format::detect(&out).is_some() {
                for (name, rec, frames) in content(&out) {
                    let (_, r, f) = want
                        .iter()
                        .find(|w| w.0 == name)
                        .unwrap_or_else(|| panic!("{format}: unknown recording {name}"));
                    assert!(
                        same(&rec, r) && frames == *f,
                        "{format} {point}:{n}: {name} is partial"
                    );
                }
            }
            // A rerun finishes with the same content as an uninterrupted import.
            assert!(import(&bags, &out, format, None).success());
            let got = content(&out);
            assert_eq!(got.len(), want.len(), "{format} {point}:{n}");
            for ((a, ra, fa), (b, rb, fb)) in got.iter().zip(&want) {
                assert_eq!(a, b);
                assert!(
                    same(ra, rb) && fa == fb,
                    "{format} {point}:{n}: {a} differs after the rerun"
                );
            }
        }
        assert!(
            killed >= 4,
            "{format}: only {killed} runs were actually killed"
        );
    }
}

#[test]
fn a_batch_with_broken_bags_imports_the_others_and_names_each_failure() {
    let dir = scratch("hostile_batch");
    let good = bags(&dir, 2);
    let bytes = std::fs::read(&good[0]).unwrap();
    let cut = dir.join("truncated-early.mcap");
    std::fs::write(&cut, &bytes[..100]).unwrap();
    // Flip a byte inside the first chunk: its CRC no longer matches.
    let mut bad = bytes.clone();
    let at = bytes.len() / 3;
    bad[at] ^= 0xff;
    let crc = dir.join("bad-crc.mcap");
    std::fs::write(&crc, &bad).unwrap();
    let garbage = dir.join("garbage.mcap");
    std::fs::write(
        &garbage,
        (0..5000u32)
            .map(|i| (i * 7919 % 251) as u8)
            .collect::<Vec<_>>(),
    )
    .unwrap();
    let zero = dir.join("zero.mcap");
    std::fs::write(&zero, b"").unwrap();
    let no_meta = dir.join("no-metadata");
    std::fs::create_dir_all(&no_meta).unwrap();
    std::fs::copy(&good[1], no_meta.join("x_0.mcap")).unwrap();
    let missing = shared("rosbag2/rosbag2_py/test/resources/mcap/talker/talker.mcap");
    // A bag cut late still holds most of its recording: imported, with a warning.
    let late = dir.join("truncated-late.mcap");
    std::fs::write(
        &late,
        &std::fs::read(&good[1]).unwrap()[..bytes.len() * 4 / 5],
    )
    .unwrap();
    let broken = [&cut, &crc, &garbage, &zero, &no_meta, &missing];
    let mut all: Vec<PathBuf> = good.clone();
    all.push(late.clone());
    all.extend(broken.iter().map(|p| p.to_path_buf()));
    let out = dir.join("ds");
    let o = bin()
        .args(["import", "--profile", "bit-bots", "--json", "-o"])
        .arg(&out)
        .args(&all)
        .output()
        .unwrap();
    assert_eq!(
        o.status.code(),
        Some(2),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let outcomes: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let outcomes = outcomes.as_array().unwrap();
    assert_eq!(outcomes.len(), all.len());
    for o in outcomes {
        let bag = o["bag"].as_str().unwrap();
        let failed = broken.iter().any(|b| b.to_str().unwrap() == bag);
        assert_eq!(o["status"] == "failed", failed, "{o}");
        if failed {
            assert!(o["reason"].as_str().is_some_and(|r| r.len() > 10), "{o}");
        }
    }
    let late_warnings = outcomes
        .iter()
        .find(|o| o["bag"] == late.to_str().unwrap())
        .unwrap()["recordings"][0]["report"]["warnings"]
        .to_string();
    assert!(late_warnings.contains("truncated"), "{late_warnings}");
    assert_eq!(Dataset::open(&out).unwrap().recordings().len(), 3);
    let reason = |p: &Path| {
        outcomes
            .iter()
            .find(|o| o["bag"] == p.to_str().unwrap())
            .unwrap()["reason"]
            .as_str()
            .unwrap()
            .to_string()
    };
    assert!(reason(&crc).contains("CRC"), "{}", reason(&crc));
    assert!(
        reason(&no_meta).contains("metadata.yaml"),
        "{}",
        reason(&no_meta)
    );
    assert!(
        reason(&missing).contains("joint states"),
        "{}",
        reason(&missing)
    );
}

#[test]
fn a_reader_during_an_import_sees_only_complete_recordings() {
    let dir = scratch("hostile_reader");
    let bags = bags(&dir, 4);
    for format in ["parquet", "sqlite"] {
        let reference = dir.join(format!("ref-{format}"));
        assert!(import(&bags, &reference, format, None).success());
        let want = content(&reference);
        let out = dir.join(format!("live-{format}"));
        let mut child = bin()
            .args(["import", "--profile", "bit-bots", "--format", format, "-o"])
            .arg(&out)
            .args(&bags)
            .stdout(std::process::Stdio::null())
            .spawn()
            .unwrap();
        let mut looks = 0;
        let mut seen = std::collections::BTreeSet::new();
        loop {
            let done = child.try_wait().unwrap().is_some();
            if soccerdata::store::Format::detect(&out).is_some() {
                if let Ok(ds) = Dataset::open(&out) {
                    looks += 1;
                    for r in ds.recordings() {
                        let (_, w, _) = want.iter().find(|w| w.0 == r.meta.name).unwrap();
                        assert!(same(r, w), "{format}: {} seen partial", r.meta.name);
                        seen.insert(r.meta.name.clone());
                    }
                }
            }
            if done {
                break;
            }
        }
        assert!(looks > 0);
        assert_eq!(
            seen.len(),
            want.len(),
            "{format}: the last look sees every recording"
        );
    }
}

/// A chunk's CRC is checked once per open file (an import's pass two skips the chunks pass
/// one checked), but only once it matched: a corrupt chunk fails every read.
#[test]
fn a_chunk_whose_crc_fails_fails_on_every_read() {
    use soccerdata::bag::{Bag, BagError, Filter, Flow};
    let dir = scratch("hostile_crc_twice");
    let mut a = Fixture::new(dir.join("plain.mcap"));
    a.duration = 2.0;
    a.compression = ChunkCompression::None;
    a.chunk_size = 64 * 1024;
    synth::write_fixture(&a).unwrap();
    let good = Bag::open(&a.output).unwrap();
    let count = || {
        let mut n = 0;
        good.read(&Filter::default(), |_| {
            n += 1;
            Ok::<_, BagError>(Flow::Continue)
        })
        .map(|()| n)
    };
    let first = count().unwrap();
    assert!(first > 100);
    assert_eq!(count().unwrap(), first, "a second read sees every message");
    let mut bytes = std::fs::read(&a.output).unwrap();
    let at = bytes.len() / 3;
    bytes[at] ^= 0xff;
    let bad = dir.join("bad.mcap");
    std::fs::write(&bad, &bytes).unwrap();
    let bag = Bag::open(&bad).unwrap();
    for read in 0..2 {
        let e = bag
            .read(&Filter::default(), |_| Ok::<_, BagError>(Flow::Continue))
            .unwrap_err()
            .to_string();
        assert!(e.contains("CRC"), "read {read}: {e}");
    }
}
