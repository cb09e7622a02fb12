//! Bags from our own generator: knobs do what they say, truncation recovers every complete
//! message, indexed reads equal filtered linear reads.

use crate::common;

use std::path::{Path, PathBuf};

use common::scratch;
use soccerdata::bag::{Bag, BagError, Filter, Flow, McapFile, Projection};
use soccerdata::joints::CANONICAL_JOINTS;
use soccerdata::synth::{self, ChunkCompression, CommandLayout, Fixture, ImageKind, Motion};

fn small(dir: &Path, name: &str) -> Fixture {
    let mut a = Fixture::new(dir.join(name));
    a.duration = 2.0;
    a.images = ImageKind::Jpeg;
    a
}

fn messages(bag: &Bag) -> Vec<(String, u64, u64, Vec<u8>)> {
    let mut out = Vec::new();
    bag.read(&Filter::default(), |m| {
        out.push((
            m.topic.name.clone(),
            m.log_time,
            m.publish_time,
            m.data.to_vec(),
        ));
        Ok::<_, BagError>(Flow::Continue)
    })
    .unwrap();
    out
}

#[test]
fn generated_bag_has_the_promised_streams_and_values() {
    let dir = scratch("synth_values");
    let args = small(&dir, "a.mcap");
    let report = synth::write_fixture(&args).unwrap();
    let bag = Bag::open(&args.output).unwrap();
    assert!(bag.warnings().is_empty(), "{:?}", bag.warnings());
    for (topic, n) in &report.messages {
        assert_eq!(bag.topic(topic).unwrap().count, *n, "{topic}");
    }
    assert_eq!(report.messages["/joint_states"], 400);
    assert_eq!(report.messages["/camera/image_proc/compressed"], 20);
    // Joint states carry the motion model's values at their stamps, bit for bit.
    let motion = Motion::new(args.seed);
    let plan = bag.topic("/joint_states").unwrap().decoder.clone().unwrap();
    let p = Projection::new(
        &plan,
        &[
            "header.stamp.sec",
            "header.stamp.nanosec",
            "name",
            "position",
        ],
    )
    .unwrap();
    let mut out = p.output();
    let mut n = 0;
    bag.read(&Filter::topics(["/joint_states"]), |m| {
        p.extract(m.data, &mut out).unwrap();
        let stamp = out.ints(0)[0] as u64 * 1_000_000_000 + out.ints(1)[0] as u64;
        let t = (stamp - args.start_ns()) as f64 / 1e9;
        let names: Vec<_> = out.texts(2, m.data).collect();
        assert_eq!(names.len(), 20);
        for (j, name) in CANONICAL_JOINTS.iter().enumerate() {
            assert_eq!(names[j], name.as_bytes());
            assert_eq!(out.floats(3)[j], motion.state(j, t));
        }
        n += 1;
        Ok::<_, BagError>(Flow::Continue)
    })
    .unwrap();
    assert_eq!(n, 400);
    // Body and head commands arrive apart.
    let plan = bag
        .topic("/DynamixelController/command")
        .unwrap()
        .decoder
        .clone()
        .unwrap();
    let p = Projection::new(&plan, &["joint_names"]).unwrap();
    let mut sizes = std::collections::BTreeSet::new();
    bag.read(&Filter::topics(["/DynamixelController/command"]), |m| {
        p.extract(m.data, &mut out).unwrap();
        sizes.insert(out.texts(0, m.data).count());
        Ok::<_, BagError>(Flow::Continue)
    })
    .unwrap();
    assert_eq!(sizes, [2, 18].into_iter().collect());
}

#[test]
fn every_command_layout_decodes_from_its_own_schema() {
    let dir = scratch("synth_layouts");
    let mut seen = Vec::new();
    for layout in [
        CommandLayout::Y2024,
        CommandLayout::Y2025,
        CommandLayout::Y2026,
        CommandLayout::Head,
    ] {
        let mut args = small(&dir, &format!("{layout:?}.mcap"));
        args.images = ImageKind::None;
        args.command_layout = layout;
        synth::write_fixture(&args).unwrap();
        let bag = Bag::open(&args.output).unwrap();
        let plan = bag
            .topic("/DynamixelController/command")
            .unwrap()
            .decoder
            .clone()
            .unwrap();
        let p = Projection::new(&plan, &["joint_names", "positions"]).unwrap();
        let mut out = p.output();
        let mut cmds = Vec::new();
        bag.read(&Filter::topics(["/DynamixelController/command"]), |m| {
            m.decode()?;
            p.extract(m.data, &mut out).unwrap();
            cmds.push(out.floats(1).to_vec());
            Ok::<_, BagError>(Flow::Continue)
        })
        .unwrap();
        seen.push(cmds);
    }
    assert!(seen.windows(2).all(|w| w[0] == w[1]));
}

#[test]
fn knobs_reorder_jump_and_drop_the_imu() {
    let dir = scratch("synth_knobs");
    let mut args = small(&dir, "k.mcap");
    args.no_imu = true;
    args.out_of_order = 0.2;
    args.clock_jump_at = Some(1.0);
    args.clock_jump_by = 0.5;
    args.full_commands = true;
    synth::write_fixture(&args).unwrap();
    let bag = Bag::open(&args.output).unwrap();
    assert!(bag.topic("/imu/data").is_none());
    let msgs = messages(&bag);
    let backwards: Vec<i64> = msgs
        .windows(2)
        .map(|w| w[1].1 as i64 - w[0].1 as i64)
        .filter(|d| *d < 0)
        .collect();
    assert!(backwards.len() > 10, "out-of-order swaps missing");
    assert!(
        backwards.iter().any(|d| *d < -400_000_000),
        "no clock jump: {backwards:?}"
    );
}

#[test]
fn the_same_arguments_write_the_same_bytes() {
    let dir = scratch("synth_determinism");
    let a = small(&dir, "one.mcap");
    let mut b = a.clone();
    b.output = dir.join("two.mcap");
    synth::write_fixture(&a).unwrap();
    synth::write_fixture(&b).unwrap();
    assert_eq!(
        std::fs::read(&a.output).unwrap(),
        std::fs::read(&b.output).unwrap()
    );
}

fn cut(src: &Path, len: usize, dst: &Path) -> PathBuf {
    let bytes = std::fs::read(src).unwrap();
    std::fs::write(dst, &bytes[..len]).unwrap();
    dst.to_path_buf()
}

/// Cuts spread over the file plus both ends.
fn cuts(len: usize) -> Vec<usize> {
    let mut v: Vec<usize> = (1..40).map(|i| len * i / 40).collect();
    v.extend([0, 1, 7, 8, 9, 20, len - 1, len - 8, len - 9]);
    v.sort();
    v.dedup();
    v
}

#[test]
fn truncated_unchunked_bag_keeps_every_complete_message() {
    let dir = scratch("synth_trunc_plain");
    let mut args = small(&dir, "full.mcap");
    args.no_chunks = true;
    synth::write_fixture(&args).unwrap();
    let full = McapFile::open(&args.output).unwrap();
    // Where each message record ends, from a walk of the intact file.
    let mut ends = Vec::new();
    let bytes = std::fs::read(&args.output).unwrap();
    full.walk(&mut |offset, rec| {
        if let mcap::records::Record::Message { data, .. } = rec {
            let len = u64::from_le_bytes(
                bytes[offset as usize + 1..offset as usize + 9]
                    .try_into()
                    .unwrap(),
            );
            ends.push(offset + 9 + len);
            let _ = data;
        }
        Ok(Flow::Continue)
    })
    .unwrap();
    let all = messages(&Bag::open(&args.output).unwrap());
    for at in cuts(bytes.len()) {
        let p = cut(&args.output, at, &dir.join("cut.mcap"));
        let complete = ends.iter().filter(|&&e| e <= at as u64).count();
        match Bag::open(&p) {
            Ok(bag) => {
                let got = messages(&bag);
                assert_eq!(got.len(), complete, "cut at {at}");
                assert_eq!(&all[..got.len()], &got[..], "cut at {at}");
                let truncation: Vec<_> = bag
                    .warnings()
                    .iter()
                    .filter(|w| w.contains("truncated"))
                    .collect();
                assert_eq!(
                    truncation.len(),
                    usize::from(at < bytes.len()),
                    "cut at {at}: {:?}",
                    bag.warnings()
                );
            }
            Err(e) => {
                assert_eq!(complete, 0, "cut at {at}: {e}");
            }
        }
    }
}

#[test]
fn truncated_chunked_bags_keep_a_prefix_and_warn_once() {
    for compression in [
        ChunkCompression::None,
        ChunkCompression::Zstd,
        ChunkCompression::Lz4,
    ] {
        let dir = scratch(&format!("synth_trunc_{compression:?}"));
        let mut args = small(&dir, "full.mcap");
        args.compression = compression;
        args.chunk_size = 64 * 1024;
        synth::write_fixture(&args).unwrap();
        let all = messages(&Bag::open(&args.output).unwrap());
        let len = std::fs::metadata(&args.output).unwrap().len() as usize;
        let mut last = 0;
        for at in cuts(len) {
            let p = cut(&args.output, at, &dir.join("cut.mcap"));
            let Ok(bag) = Bag::open(&p) else {
                assert_eq!(
                    last, 0,
                    "{compression:?}: cut at {at} failed after messages were recoverable"
                );
                continue;
            };
            let got = messages(&bag);
            assert_eq!(&all[..got.len()], &got[..], "{compression:?} cut at {at}");
            assert!(
                got.len() >= last,
                "{compression:?}: cut at {at} recovered less than a shorter cut"
            );
            last = got.len();
            let n = bag
                .warnings()
                .iter()
                .filter(|w| w.contains("truncated"))
                .count();
            assert_eq!(n, 1, "{compression:?} cut at {at}: {:?}", bag.warnings());
        }
        assert!(
            last > all.len() / 2,
            "{compression:?}: only {last} of {}",
            all.len()
        );
    }
}

#[test]
fn indexed_reads_equal_filtered_linear_reads() {
    let dir = scratch("synth_indexed");
    let mut args = small(&dir, "i.mcap");
    args.compression = ChunkCompression::Zstd;
    args.chunk_size = 32 * 1024;
    synth::write_fixture(&args).unwrap();
    let bag = Bag::open(&args.output).unwrap();
    let all = messages(&bag);
    let (start, end) = bag.time_range().unwrap();
    for (topics, range) in [
        (vec!["/joint_states"], None),
        (vec!["/gamestate", "/tf"], None),
        (
            vec!["/joint_states"],
            Some((start + 500_000_000, start + 1_200_000_000)),
        ),
        (vec!["/no/such/topic"], None),
    ] {
        let filter = Filter {
            topics: Some(topics.iter().map(|s| s.to_string()).collect()),
            start_ns: range.map(|r| r.0),
            end_ns: range.map(|r| r.1),
        };
        let mut got = Vec::new();
        bag.read(&filter, |m| {
            got.push((
                m.topic.name.clone(),
                m.log_time,
                m.publish_time,
                m.data.to_vec(),
            ));
            Ok::<_, BagError>(Flow::Continue)
        })
        .unwrap();
        let want: Vec<_> = all
            .iter()
            .filter(|m| topics.contains(&m.0.as_str()))
            .filter(|m| range.is_none_or(|(a, b)| m.1 >= a && m.1 <= b))
            .cloned()
            .collect();
        assert_eq!(got, want, "{topics:?} {range:?}");
        assert!(end > start);
    }
}

#[test]
fn the_embedded_sample_is_what_the_generator_writes() {
    let dir = scratch("synth_sample");
    let mut args = Fixture::new(dir.join("sample.mcap"));
    args.duration = 12.0;
    args.images = ImageKind::Jpeg;
    args.compression = ChunkCompression::Zstd;
    synth::write_fixture(&args).unwrap();
    let sample = Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/sample.mcap");
    assert!(
        std::fs::read(&args.output).unwrap() == std::fs::read(sample).unwrap(),
        "fixtures/sample.mcap is stale: regenerate it with the command in fixtures/README.md"
    );
}
