//! Real rosbag2 test bags: counts, every primitive, skipped channels, `.db3` twins.

use crate::common;

use std::collections::BTreeMap;
use std::path::Path;

use common::{cat, shared};
use soccerdata::bag::{Bag, BagError, Filter, Flow};

/// Messages actually read per topic.
fn read_counts(bag: &Bag) -> BTreeMap<String, u64> {
    let mut counts = BTreeMap::new();
    bag.read(&Filter::default(), |m| {
        *counts.entry(m.topic.name.clone()).or_insert(0) += 1;
        Ok::<_, BagError>(Flow::Continue)
    })
    .unwrap();
    counts
}

fn bag_dirs() -> Vec<std::path::PathBuf> {
    fn walk(dir: &Path, out: &mut Vec<std::path::PathBuf>) {
        for e in std::fs::read_dir(dir).unwrap().flatten() {
            let p = e.path();
            if p.is_dir() {
                if p.join("metadata.yaml").is_file() {
                    out.push(p.clone());
                }
                walk(&p, out);
            }
        }
    }
    let mut out = Vec::new();
    walk(&shared("rosbag2"), &mut out);
    out.sort();
    out
}

#[test]
fn counts_match_metadata_of_every_directory() {
    let dirs = bag_dirs();
    assert!(dirs.len() >= 10, "found only {dirs:?}");
    for dir in dirs {
        let bag = Bag::open(&dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display()));
        let meta = bag.metadata().unwrap();
        let read = read_counts(&bag);
        let mut total = 0;
        for t in &meta.topics_with_message_count {
            let name = &t.topic_metadata.name;
            let topic = bag.topic(name);
            let count = topic.map_or(0, |t| t.count);
            assert_eq!(count, t.message_count, "{}: {name}", dir.display());
            if topic.is_some_and(|t| t.decoder.is_ok()) {
                assert_eq!(
                    read.get(name).copied().unwrap_or(0),
                    t.message_count,
                    "{}: read {name}",
                    dir.display()
                );
            }
            total += count;
        }
        assert_eq!(total, meta.message_count, "{}", dir.display());
    }
}

/// `info` marks these: rosbag2 wrote each topic's offered QoS into `metadata.yaml` as well as
/// into the storage file, as a YAML string (durability `1`, up to Iron) or a list (Jazzy:
/// `transient_local`).
#[test]
fn latched_topics_are_those_offered_transient_local() {
    let (mut latched, mut checked) = (0, 0);
    for dir in bag_dirs() {
        let text = std::fs::read_to_string(dir.join("metadata.yaml")).unwrap();
        let meta: serde_yaml::Value = serde_yaml::from_str(&text).unwrap();
        let bag = Bag::open(&dir).unwrap();
        let topics = &meta["rosbag2_bagfile_information"]["topics_with_message_count"];
        for t in topics.as_sequence().unwrap() {
            let m = &t["topic_metadata"];
            let qos = match &m["offered_qos_profiles"] {
                serde_yaml::Value::String(s) => s.clone(),
                v => serde_yaml::to_string(v).unwrap(),
            };
            let want = qos.lines().any(|l| {
                let l = l.trim().trim_start_matches("- ");
                l == "durability: 1" || l == "durability: transient_local"
            });
            let name = m["name"].as_str().unwrap();
            if let Some(topic) = bag.topic(name) {
                assert_eq!(topic.latched, want, "{}: {name}", dir.display());
                latched += usize::from(want);
                checked += 1;
            }
        }
    }
    assert!(
        latched >= 3 && checked > latched,
        "{latched} latched of {checked}"
    );
}

#[test]
fn split_bag_reads_all_files_in_order() {
    let bag = Bag::open(shared("rosbag2/rosbag2_py/test/resources/mcap/wbag")).unwrap();
    assert_eq!(bag.files().len(), 5);
    let msgs = cat(&bag);
    assert_eq!(msgs.len() as u64, bag.metadata().unwrap().message_count);
}

#[test]
fn cdr_test_decodes_every_primitive_and_array() {
    for f in [
        "rosbag2/rosbag2_tests/resources/mcap/cdr_test/cdr_test_0.mcap",
        "rosbag2/rosbag2_tests/resources/sqlite3/cdr_test/cdr_test_0.db3",
    ] {
        let bag = Bag::open(shared(f)).unwrap();
        assert!(bag.warnings().is_empty(), "{:?}", bag.warnings());
        let mut seen = BTreeMap::new();
        bag.read(&Filter::default(), |m| {
            let (v, used) = m.plan().decode_counted(m.data).map_err(|e| m.error(e))?;
            // The value must account for the payload up to the final alignment padding.
            assert!(
                m.data.len() - used < 8,
                "{f}: {} of {} bytes used",
                used,
                m.data.len()
            );
            let j = v.to_json(soccerdata::bag::BytesAs::Digest);
            *seen.entry(m.topic.type_name.clone()).or_insert(0) += 1;
            if m.topic.type_name.ends_with("BasicTypes") {
                let o = j.as_object().unwrap();
                for k in [
                    "bool_value",
                    "byte_value",
                    "char_value",
                    "float32_value",
                    "float64_value",
                    "int8_value",
                    "uint8_value",
                    "int16_value",
                    "uint16_value",
                    "int32_value",
                    "uint32_value",
                    "int64_value",
                    "uint64_value",
                ] {
                    assert!(o.contains_key(k), "{f}: no {k}");
                }
            } else {
                let o = j.as_object().unwrap();
                assert!(o.contains_key("string_values") && o.contains_key("basic_types_values"));
            }
            Ok::<_, BagError>(Flow::Continue)
        })
        .unwrap();
        assert_eq!(seen.values().sum::<u64>(), 7, "{f}: {seen:?}");
    }
}

fn warned(bag: &Bag, topic: &str) -> bool {
    bag.warnings().iter().any(|w| w.contains(topic))
}

#[test]
fn wrong_encoding_is_skipped_with_a_warning_naming_the_topic() {
    let bag = Bag::open(shared(
        "rosbag2/rosbag2_tests/resources/mcap/wrong_rmw_test/wrong_rmw_test_0.mcap",
    ))
    .unwrap();
    for t in ["/test_topic", "/array_topic"] {
        assert!(warned(&bag, t));
        let topic = bag.topic(t).unwrap();
        assert!(topic.decoder.as_ref().unwrap_err().contains("wrong_format"));
    }
    assert!(read_counts(&bag).is_empty());
}

#[test]
fn empty_schema_is_skipped_and_the_rest_read() {
    let bag = Bag::open(shared(
        "rosbag2/rosbag2_py/test/resources/mcap/convert_a/rewriter_a_0.mcap",
    ))
    .unwrap();
    assert!(warned(&bag, "a_empty"));
    assert_eq!(
        read_counts(&bag),
        BTreeMap::from([("b_basictypes".to_string(), 50)])
    );
}

#[test]
fn service_schemas_are_skipped_and_the_rest_read() {
    let bag = Bag::open(shared(
        "rosbag2/rosbag2_tests/resources/mcap/bag_with_topics_and_service_events/bag_with_topics_and_service_events.mcap",
    ))
    .unwrap();
    assert!(warned(&bag, "/test_service1/_service_event"));
    assert!(warned(&bag, "/test_service2/_service_event"));
    let counts = read_counts(&bag);
    assert_eq!(counts.get("/test_topic1"), Some(&1));
    assert_eq!(counts.get("/test_topic2"), Some(&1));
    let only = Bag::open(shared(
        "rosbag2/rosbag2_cpp/test/rosbag2_cpp/bags/only_services.mcap",
    ))
    .unwrap();
    assert!(warned(&only, "/add_two_ints/_service_event"));
}

#[test]
fn duplicate_msg_sections_and_empty_channels() {
    let bag = Bag::open(shared(
        "rosbag2/rosbag2_py/test/resources/mcap/talker/talker.mcap",
    ))
    .unwrap();
    assert!(bag.warnings().is_empty(), "{:?}", bag.warnings());
    let counts = read_counts(&bag);
    assert_eq!(counts.get("/topic"), Some(&10));
    assert_eq!(counts.get("/rosout"), Some(&10));
    assert_eq!(bag.topic("/parameter_events").unwrap().count, 0);
}

#[test]
fn type_name_without_msg_part() {
    let bag = Bag::open(shared(
        "rosbag2/rosbag2_transport/test/resources/mcap/test_bag_for_seek/test_bag_for_seek_0.mcap",
    ))
    .unwrap();
    assert_eq!(
        bag.topic("topic1").unwrap().type_name,
        "test_msgs/BasicTypes"
    );
    assert_eq!(read_counts(&bag).get("topic1"), Some(&5));
}

/// Decoded messages keyed so that file order does not matter: (topic, time, json).
fn decoded(bag: &Bag, topics: &[String]) -> Vec<(String, u64, String)> {
    let mut out = Vec::new();
    bag.read(
        &Filter {
            topics: Some(topics.to_vec()),
            ..Filter::default()
        },
        |m| {
            let j = m.decode()?.to_json(soccerdata::bag::BytesAs::Digest);
            out.push((m.topic.name.clone(), m.log_time, j.to_string()));
            Ok::<_, BagError>(Flow::Continue)
        },
    )
    .unwrap();
    out.sort();
    out
}

/// Topics whose every message decodes with nothing left over.
fn cleanly_decodable(bag: &Bag) -> Vec<String> {
    let mut bad = std::collections::BTreeSet::new();
    bag.read(&Filter::default(), |m| {
        if m.decode().is_err() {
            bad.insert(m.topic.name.clone());
        }
        Ok::<_, BagError>(Flow::Continue)
    })
    .unwrap();
    bag.topics()
        .iter()
        .filter(|t| t.decoder.is_ok() && !bad.contains(&t.name))
        .map(|t| t.name.clone())
        .collect()
}

#[test]
fn a_definition_that_does_not_fit_the_payload_is_an_error() {
    // talker.db3 carries placeholder definitions (`uint8 level` for rcl_interfaces/msg/Log).
    let bag = Bag::open(shared(
        "rosbag2/rosbag2_py/test/resources/sqlite3/talker/talker.db3",
    ))
    .unwrap();
    let mut errors = Vec::new();
    bag.read(&Filter::topics(["/rosout"]), |m| {
        errors.push(m.decode().unwrap_err().to_string());
        Ok::<_, BagError>(Flow::Continue)
    })
    .unwrap();
    assert_eq!(errors.len(), 10);
    assert!(
        errors[0].contains("/rosout") && errors[0].contains("does not match"),
        "{}",
        errors[0]
    );
}

#[test]
fn every_db3_twin_decodes_like_its_mcap() {
    let mut pairs = 0;
    let mut stack = vec![shared("rosbag2")];
    while let Some(dir) = stack.pop() {
        for e in std::fs::read_dir(&dir).unwrap().flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
                continue;
            }
            if p.extension().is_none_or(|e| e != "db3") {
                continue;
            }
            let s = p
                .to_string_lossy()
                .replace("/sqlite3/", "/mcap/")
                .replace(".db3", ".mcap");
            let twin = Path::new(&s);
            if !twin.exists() {
                continue;
            }
            let a = Bag::open(&p).unwrap();
            let b = Bag::open(twin).unwrap();
            // rosbag2_cpp's topics_and_services.{db3,mcap} are two separate recordings.
            if a.time_range() != b.time_range() {
                continue;
            }
            let clean_b = cleanly_decodable(&b);
            let both: Vec<String> = cleanly_decodable(&a)
                .into_iter()
                .filter(|t| clean_b.contains(t))
                .collect();
            let (da, db) = (decoded(&a, &both), decoded(&b, &both));
            assert_eq!(da.len(), db.len(), "{}", p.display());
            assert_eq!(da, db, "{} vs its .mcap", p.display());
            pairs += 1;
        }
    }
    assert!(pairs >= 8, "only {pairs} twins");
}
