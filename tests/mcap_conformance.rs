//! The foxglove/mcap conformance suite (streamed reads) and the `mcap` crate's own odd files.

use crate::common;

use common::shared;
use mcap::records::Record;
use serde_json::{json, Value as J};
use soccerdata::bag::{Bag, BagError, Flow, McapFile, WalkEnd};

fn s(v: impl ToString) -> J {
    J::String(v.to_string())
}

fn bytes(b: &[u8]) -> J {
    J::Array(b.iter().map(s).collect())
}

fn map<K: ToString, V: ToString>(m: impl IntoIterator<Item = (K, V)>) -> J {
    J::Object(m.into_iter().map(|(k, v)| (k.to_string(), s(v))).collect())
}

/// A record in the suite's JSON form (`{"type", "fields": [[name, value]...]}`, names sorted).
fn to_json(rec: &Record<'_>) -> Option<J> {
    let (ty, fields): (&str, Vec<(&str, J)>) = match rec {
        Record::Header(h) => (
            "Header",
            vec![("library", s(&h.library)), ("profile", s(&h.profile))],
        ),
        Record::Footer(f) => (
            "Footer",
            vec![
                ("summary_crc", s(f.summary_crc)),
                ("summary_offset_start", s(f.summary_offset_start)),
                ("summary_start", s(f.summary_start)),
            ],
        ),
        Record::Schema { header, data } => (
            "Schema",
            vec![
                ("data", bytes(data)),
                ("encoding", s(&header.encoding)),
                ("id", s(header.id)),
                ("name", s(&header.name)),
            ],
        ),
        Record::Channel(c) => (
            "Channel",
            vec![
                ("id", s(c.id)),
                ("message_encoding", s(&c.message_encoding)),
                (
                    "metadata",
                    J::Object(
                        c.metadata
                            .iter()
                            .map(|(k, v)| (k.clone(), J::String(v.clone())))
                            .collect(),
                    ),
                ),
                ("schema_id", s(c.schema_id)),
                ("topic", s(&c.topic)),
            ],
        ),
        Record::Message { header, data } => (
            "Message",
            vec![
                ("channel_id", s(header.channel_id)),
                ("data", bytes(data)),
                ("log_time", s(header.log_time)),
                ("publish_time", s(header.publish_time)),
                ("sequence", s(header.sequence)),
            ],
        ),
        Record::ChunkIndex(c) => (
            "ChunkIndex",
            vec![
                ("chunk_length", s(c.chunk_length)),
                ("chunk_start_offset", s(c.chunk_start_offset)),
                ("compressed_size", s(c.compressed_size)),
                ("compression", s(&c.compression)),
                ("message_end_time", s(c.message_end_time)),
                ("message_index_length", s(c.message_index_length)),
                ("message_index_offsets", map(c.message_index_offsets.iter())),
                ("message_start_time", s(c.message_start_time)),
                ("uncompressed_size", s(c.uncompressed_size)),
            ],
        ),
        Record::Attachment { header, data, .. } => (
            "Attachment",
            vec![
                ("create_time", s(header.create_time)),
                ("data", bytes(data)),
                ("log_time", s(header.log_time)),
                ("media_type", s(&header.media_type)),
                ("name", s(&header.name)),
            ],
        ),
        Record::AttachmentIndex(a) => (
            "AttachmentIndex",
            vec![
                ("create_time", s(a.create_time)),
                ("data_size", s(a.data_size)),
                ("length", s(a.length)),
                ("log_time", s(a.log_time)),
                ("media_type", s(&a.media_type)),
                ("name", s(&a.name)),
                ("offset", s(a.offset)),
            ],
        ),
        Record::Statistics(st) => (
            "Statistics",
            vec![
                ("attachment_count", s(st.attachment_count)),
                ("channel_count", s(st.channel_count)),
                (
                    "channel_message_counts",
                    map(st.channel_message_counts.iter()),
                ),
                ("chunk_count", s(st.chunk_count)),
                ("message_count", s(st.message_count)),
                ("message_end_time", s(st.message_end_time)),
                ("message_start_time", s(st.message_start_time)),
                ("metadata_count", s(st.metadata_count)),
                ("schema_count", s(st.schema_count)),
            ],
        ),
        Record::Metadata(m) => (
            "Metadata",
            vec![
                (
                    "metadata",
                    J::Object(
                        m.metadata
                            .iter()
                            .map(|(k, v)| (k.clone(), J::String(v.clone())))
                            .collect(),
                    ),
                ),
                ("name", s(&m.name)),
            ],
        ),
        Record::MetadataIndex(m) => (
            "MetadataIndex",
            vec![
                ("length", s(m.length)),
                ("name", s(&m.name)),
                ("offset", s(m.offset)),
            ],
        ),
        Record::SummaryOffset(o) => (
            "SummaryOffset",
            vec![
                ("group_length", s(o.group_length)),
                ("group_opcode", s(o.group_opcode)),
                ("group_start", s(o.group_start)),
            ],
        ),
        Record::DataEnd(d) => ("DataEnd", vec![("data_section_crc", s(d.data_section_crc))]),
        Record::MessageIndex(_) | Record::Chunk { .. } | Record::Unknown { .. } => return None,
    };
    Some(
        json!({"type": ty, "fields": fields.into_iter().map(|(k, v)| json!([k, v])).collect::<Vec<_>>()}),
    )
}

#[test]
fn every_conformance_file_reads_as_expected() {
    let root = shared("mcap-conformance");
    let mut files = 0;
    for dir in std::fs::read_dir(&root).unwrap().flatten() {
        if !dir.path().is_dir() || dir.file_name() == "_reference" {
            continue;
        }
        for f in std::fs::read_dir(dir.path()).unwrap().flatten() {
            let p = f.path();
            if p.extension().is_none_or(|e| e != "mcap") {
                continue;
            }
            let expected: J =
                serde_json::from_str(&std::fs::read_to_string(p.with_extension("json")).unwrap())
                    .unwrap();
            let file = McapFile::open(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
            let mut got = Vec::new();
            let end = file
                .walk(&mut |_, rec| {
                    got.extend(to_json(&rec));
                    Ok(Flow::Continue)
                })
                .unwrap();
            assert_eq!(end, WalkEnd::Complete, "{}", p.display());
            assert_eq!(J::Array(got), expected["records"], "{}", p.display());
            files += 1;
        }
    }
    assert_eq!(files, 208);
}

#[test]
fn a_chunk_that_was_never_closed_is_a_clean_error() {
    let err = Bag::open(shared("mcap-crate/chunk_not_closed.mcap"))
        .err()
        .expect("must fail");
    let text = err.to_string();
    assert!(
        text.contains("chunk_not_closed.mcap") && text.contains("byte"),
        "{text}"
    );
}

#[test]
fn zstd_chunk_with_padding_yields_its_twelve_messages() {
    let file = McapFile::open(&shared("mcap-crate/zstd_chunk_with_padding.mcap")).unwrap();
    let mut n = 0;
    file.walk(&mut |_, rec| {
        if let Record::Message { .. } = rec {
            n += 1;
        }
        Ok(Flow::Continue)
    })
    .unwrap();
    assert_eq!(n, 12);
}

#[test]
fn ros1_files_of_the_crate_read_fully() {
    for f in ["mcap-crate/compressed.mcap", "mcap-crate/uncompressed.mcap"] {
        let file = McapFile::open(&shared(f)).unwrap();
        let mut n = 0;
        file.walk(&mut |_, rec| {
            if let Record::Message { .. } = rec {
                n += 1;
            }
            Ok::<_, BagError>(Flow::Continue)
        })
        .unwrap();
        assert_eq!(n, 826, "{f}");
        // ROS 1 channels are not cdr: listed, skipped with a warning, never a failure.
        let bag = Bag::open(shared(f)).unwrap();
        assert!(bag.topics().iter().all(|t| t.decoder.is_err()));
        assert!(!bag.warnings().is_empty());
    }
}
