//! Both stores: the SQLite schema is SoccerDiffusion's to the byte, Python reads it, Parquet
//! reads back what was written; the CLI imports batches, skips, forces and shards.

use crate::common;

use std::path::{Path, PathBuf};
use std::process::Command;

use common::{scratch, shared};
use soccerdata::import::{BagImport, ImportOptions, ImportProfile};
use soccerdata::store::Manifest;
use soccerdata::store::{shift_angle, Dataset};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_soccerdata"))
}

fn sample() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/sample.mcap")
}

fn import(args: &[&str]) -> (i32, String) {
    let out = bin().arg("import").args(args).output().unwrap();
    let text =
        String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr);
    (out.status.code().unwrap_or(-1), text)
}

fn schema(db: &Path) -> Vec<(String, String, Option<String>)> {
    let conn =
        rusqlite::Connection::open_with_flags(db, rusqlite::OpenFlags::SQLITE_OPEN_READ_ONLY)
            .unwrap();
    let mut st = conn
        .prepare("SELECT type, name, sql FROM sqlite_master WHERE name NOT LIKE 'soccerdata%' AND name NOT LIKE '%soccerdata%' ORDER BY name")
        .unwrap();
    st.query_map([], |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?)))
        .unwrap()
        .map(Result::unwrap)
        .collect()
}

#[test]
fn sqlite_has_soccerdiffusions_exact_schema_and_python_reads_it() {
    let dir = scratch("stores_sqlite");
    let db = dir.join("d.sqlite");
    let (code, text) = import(&[
        sample().to_str().unwrap(),
        "--profile",
        "bit-bots",
        "-o",
        db.to_str().unwrap(),
        "--format",
        "sqlite",
    ]);
    assert_eq!(code, 0, "{text}");
    assert_eq!(
        schema(&db),
        schema(&shared("soccerdiffusion/bitbots_raw_2s.sqlite3"))
    );

    let rec = BagImport::open(
        &sample(),
        &ImportProfile::load("bit-bots").unwrap(),
        &ImportOptions::default(),
    )
    .unwrap()
    .recordings
    .remove(0);
    // Each frame's stamp is its own time, read back exactly.
    let stored = soccerdata::store::Dataset::open(&db).unwrap();
    assert_eq!(stored.recordings()[0].frame_times_ns, rec.frame_times_ns);
    assert!(!rec.frame_times_ns.is_empty());
    let n = rec.ticks.len();
    let changes = 1 + rec
        .ticks
        .game_state
        .windows(2)
        .filter(|w| w[0] != w[1])
        .count();
    let expected = serde_json::json!({
        "counts": {"Recording": 1, "JointStates": n, "JointCommands": n, "Rotation": n,
                   "GameState": changes, "Image": rec.frame_times_ns.len()},
        "first_state_shifted": [shift_angle(rec.ticks.joint_state[0][0]), shift_angle(rec.ticks.joint_state[0][17]), std::f64::consts::PI],
        "recording": ["Bit-Bots", "Wolfgang-OP", 480, 480],
    });
    common::python(
        "check_sqlite.py",
        &[db.as_os_str(), std::ffi::OsStr::new(&expected.to_string())],
    );
}

#[test]
fn parquet_reads_back_what_import_resampled() {
    let dir = scratch("stores_parquet");
    let ds = dir.join("ds");
    let (code, text) = import(&[
        sample().to_str().unwrap(),
        "--profile",
        "bit-bots",
        "-o",
        ds.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{text}");
    let m = Manifest::load(&ds).unwrap();
    assert_eq!(m.recordings.len(), 1);
    let e = &m.recordings[0];
    let dataset = Dataset::open(&ds).unwrap();
    let stored = &dataset.recordings()[0];
    let rec = BagImport::open(
        &sample(),
        &ImportProfile::load("bit-bots").unwrap(),
        &ImportOptions::default(),
    )
    .unwrap()
    .recordings
    .remove(0);
    assert_eq!(stored.ticks, rec.ticks);
    assert_eq!(stored.frame_times_ns, rec.frame_times_ns);
    assert_eq!(e.rows.ticks as usize, rec.ticks.len());
    assert_eq!(e.rows.frames as usize, rec.frame_times_ns.len());
    let frame = dataset.frame_bytes(0, 0).unwrap();
    assert!(dataset.frame_bytes(0, e.rows.frames as u32 - 1).is_ok());
    let img = image::load_from_memory(&frame).unwrap();
    assert_eq!((img.width(), img.height()), (480, 480));
}

#[test]
fn a_batch_names_each_failure_imports_the_rest_and_exits_2() {
    let dir = scratch("stores_batch");
    let garbage = dir.join("garbage.mcap");
    std::fs::write(&garbage, b"this is not a bag at all").unwrap();
    let empty = dir.join("empty.mcap");
    std::fs::write(&empty, b"").unwrap();
    let talker = shared("rosbag2/rosbag2_py/test/resources/mcap/talker/talker.mcap");
    let ds = dir.join("ds");
    let bags = [sample(), garbage.clone(), empty.clone(), talker.clone()];
    let mut args: Vec<&str> = bags.iter().map(|b| b.to_str().unwrap()).collect();
    args.extend(["--profile", "bit-bots", "-o", ds.to_str().unwrap()]);
    let (code, text) = import(&args);
    assert_eq!(code, 2, "{text}");
    for b in [&garbage, &empty, &talker] {
        let line = text
            .lines()
            .find(|l| l.starts_with("FAILED") && l.contains(b.to_str().unwrap()))
            .unwrap_or_else(|| panic!("{text}"));
        assert!(
            line.len() > b.to_str().unwrap().len() + 10,
            "no reason given: {line}"
        );
    }
    assert_eq!(Manifest::load(&ds).unwrap().recordings.len(), 1);
    // Again: the imported bag is skipped by content, not re-imported.
    let (code, text) = import(&[
        sample().to_str().unwrap(),
        "--profile",
        "bit-bots",
        "-o",
        ds.to_str().unwrap(),
    ]);
    assert_eq!(code, 0);
    assert!(text.contains("skipped"), "{text}");
    let (code, text) = import(&[
        sample().to_str().unwrap(),
        "--profile",
        "bit-bots",
        "-o",
        ds.to_str().unwrap(),
        "--force",
    ]);
    assert_eq!(code, 0, "{text}");
    assert!(text.contains("imported"), "{text}");
    let m = Manifest::load(&ds).unwrap();
    assert_eq!(m.recordings.len(), 1);
    assert!(ds
        .join(&m.recordings[0].path)
        .join("ticks.parquet")
        .is_file());
}

/// Shards of a bag list, one given as `K/N` and one read from a Slurm array job's
/// variables, import disjoint parts; merged, they hold what one import of the whole list
/// holds, ticks and stored JPEG bytes alike.
#[test]
fn shards_split_a_bag_list_and_merge_into_one_import() {
    let dir = scratch("stores_shard");
    let mut bags = Vec::new();
    for i in 0..3 {
        let mut a = soccerdata::synth::Fixture::new(dir.join(format!("b{i}.mcap")));
        a.duration = 1.5;
        a.images = soccerdata::synth::ImageKind::Jpeg;
        a.seed = i + 10;
        soccerdata::synth::write_fixture(&a).unwrap();
        bags.push(a.output);
    }
    let bag_args: Vec<String> = bags.iter().map(|b| b.display().to_string()).collect();
    let import_to = |ds: &Path, extra: &[&str], env: &[(&str, &str)]| {
        let out = bin()
            .arg("import")
            .args(&bag_args)
            .args(["--profile", "bit-bots", "-o"])
            .arg(ds)
            .args(extra)
            .envs(env.iter().copied())
            .output()
            .unwrap();
        let text = String::from_utf8_lossy(&out.stdout).into_owned()
            + &String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "{text}");
        let mut names: Vec<String> = Manifest::load(ds)
            .unwrap()
            .recordings
            .into_iter()
            .map(|e| e.meta.name)
            .collect();
        names.sort();
        (names, text)
    };
    let (first, _) = import_to(&dir.join("ds1"), &["--shard", "1/2"], &[]);
    // `sbatch --array=0-1`'s second task.
    let slurm = [
        ("SLURM_ARRAY_TASK_ID", "1"),
        ("SLURM_ARRAY_TASK_MIN", "0"),
        ("SLURM_ARRAY_TASK_COUNT", "2"),
    ];
    let (second, text) = import_to(&dir.join("ds2"), &["--shard", "auto"], &slurm);
    assert!(text.contains("shard 2/2"), "{text}");
    assert_eq!(first, ["b0", "b2"]);
    assert_eq!(second, ["b1"]);
    let (whole, _) = import_to(&dir.join("one"), &[], &[]);
    // The shards merge into one dataset; merging again adds nothing.
    let all = dir.join("all");
    for _ in 0..2 {
        let out = bin()
            .args(["merge", "-o", all.to_str().unwrap()])
            .arg(dir.join("ds1"))
            .arg(dir.join("ds2"))
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    // SQLite, imported in two runs, the last bag first.
    let db = dir.join("d.sqlite");
    for part in [&bag_args[2..], &bag_args[..2]] {
        let out = bin()
            .arg("import")
            .args(part)
            .args(["--profile", "bit-bots", "--format", "sqlite", "-o"])
            .arg(&db)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "{err}");
    }
    let (merged, one, sqlite) = (
        Dataset::open(&all).unwrap(),
        Dataset::open(dir.join("one")).unwrap(),
        Dataset::open(&db).unwrap(),
    );
    // Each lists its recordings in one order, whatever order they were committed in (the
    // merge wrote b0, b2, b1; one import's bags finish in a race): a seeded training run
    // follows that order.
    let names = |d: &Dataset| -> Vec<String> {
        d.recordings().iter().map(|r| r.meta.name.clone()).collect()
    };
    assert_eq!(names(&merged), whole);
    assert_eq!(names(&one), whole);
    assert_eq!(names(&sqlite), whole);
    for (r, (got, rec)) in merged.recordings().iter().zip(one.recordings()).enumerate() {
        assert_eq!(got.meta.source_hash, rec.meta.source_hash);
        assert_eq!(got.ticks, rec.ticks, "{}", rec.meta.name);
        assert_eq!(got.frame_times_ns, rec.frame_times_ns);
        assert!(!rec.frame_times_ns.is_empty());
        for f in 0..rec.frame_times_ns.len() as u32 {
            assert_eq!(
                merged.frame_bytes(r, f).unwrap(),
                one.frame_bytes(r, f).unwrap()
            );
        }
    }
}

#[test]
fn unknown_profile_and_bad_shard_are_usage_errors() {
    let (code, text) = import(&[
        sample().to_str().unwrap(),
        "--profile",
        "nope",
        "-o",
        "/tmp/x",
    ]);
    assert_eq!(code, 1, "{text}");
    assert!(text.contains("nope"));
    let (code, _) = import(&[
        sample().to_str().unwrap(),
        "--profile",
        "bit-bots",
        "-o",
        "/tmp/x",
        "--shard",
        "3/2",
    ]);
    assert_eq!(code, 1, "a bad argument is a usage error");
    // `auto` outside an array job says which variables it looked for.
    let out = bin()
        .args([
            "import",
            sample().to_str().unwrap(),
            "--profile",
            "bit-bots",
        ])
        .args(["-o", "/tmp/x", "--shard", "auto"])
        .env_remove("SLURM_ARRAY_TASK_ID")
        .env_remove("SGE_TASK_ID")
        .env_remove("LSB_JOBINDEX")
        .env_remove("PBS_ARRAY_INDEX")
        .env_remove("JOB_COMPLETION_INDEX")
        .env_remove("AWS_BATCH_JOB_ARRAY_INDEX")
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        text.contains("not in an array job") && text.contains("SLURM_ARRAY_TASK_ID"),
        "{text}"
    );
}

/// `embed` with torchvision's ResNet-18 (random weights, random batch-norm statistics)
/// into both stores: Python's sqlite3 reads `Image.embedding` as float32s equal to
/// torchvision's features of the same frames; Parquet's features read back equal to the
/// backbone's; a second run changes nothing; other weights replace them.
#[test]
fn embed_stores_torchvisions_resnet18_features_in_both_stores() {
    use soccerdata::model::{Backbone, FrozenBackbone};
    use soccerdata::store::embeddings;
    let dir = scratch("embed");
    let weights = dir.join("resnet18.safetensors");
    common::torch_python(
        "check_embedding.py",
        &["weights".as_ref(), weights.as_os_str()],
    );
    let mut fixture = soccerdata::synth::Fixture::new(dir.join("cam.mcap"));
    fixture.duration = 1.5;
    fixture.images = soccerdata::synth::ImageKind::Jpeg;
    soccerdata::synth::write_fixture(&fixture).unwrap();
    let backbone = FrozenBackbone::load(Backbone::Resnet18, &weights).unwrap();
    for format in ["sqlite", "parquet"] {
        let out = dir.join(format!("ds-{format}"));
        let (code, text) = import(&[
            "--profile",
            "bit-bots",
            "--format",
            format,
            "-o",
            out.to_str().unwrap(),
            fixture.output.to_str().unwrap(),
        ]);
        assert_eq!(code, 0, "{text}");
        let run = |w: &Path, more: &[&str]| {
            bin()
                .arg("embed")
                .arg(&out)
                .args([
                    "--backbone",
                    "resnet18",
                    "--batch",
                    "4",
                    "--json",
                    "--weights",
                ])
                .arg(w)
                .args(more)
                .output()
                .unwrap()
        };
        let embed = |w: &Path| {
            let o = run(w, &[]);
            assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
            serde_json::from_slice::<serde_json::Value>(&o.stdout).unwrap()
        };
        let first = embed(&weights);
        let ds = Dataset::open(&out).unwrap();
        let frames = ds.recordings()[0].frame_times_ns.len();
        assert!(frames >= 10, "{frames} frames");
        assert_eq!(first["frames"], frames as u64, "{first}");
        let stored = embeddings::load(&ds, 0).unwrap().expect("features stored");
        assert_eq!(stored.info.as_ref(), Some(backbone.info()));
        assert_eq!((stored.dims, stored.features.len()), (512, frames * 512));
        for f in [0, frames - 1] {
            let want = backbone.features(&ds.frame_rgb(0, f as u32).unwrap());
            assert_eq!(
                &stored.features[f * 512..(f + 1) * 512],
                &want[..],
                "frame {f}"
            );
        }
        let again = embed(&weights);
        assert_eq!(
            (&again["frames"], &again["unchanged"]),
            (&0.into(), &1.into()),
            "{again}"
        );
        if format == "sqlite" {
            // torchvision on the frames as the backbone saw them: resized to 224 x 224.
            let (raw, ids) = frames_as_seen(&out, &ds, &dir);
            common::torch_python(
                "check_embedding.py",
                &[
                    "check".as_ref(),
                    weights.as_os_str(),
                    out.as_os_str(),
                    raw.as_os_str(),
                    ids.as_ref(),
                ],
            );
        }
        // Other weights: the features are made again, and the record says whose they are.
        let other = dir.join("other.safetensors");
        if !other.exists() {
            common::torch_python(
                "check_embedding.py",
                &["weights".as_ref(), other.as_os_str(), "8".as_ref()],
            );
        }
        let replaced = embed(&other);
        assert_eq!(replaced["frames"], frames as u64, "{replaced}");
        let info = embeddings::load(&Dataset::open(&out).unwrap(), 0)
            .unwrap()
            .and_then(|e| e.info)
            .unwrap();
        assert_eq!(
            info.weights_sha256, replaced["weights_sha256"],
            "{replaced}"
        );
        assert_ne!(&info, backbone.info());
        if format == "sqlite" {
            // Features without soccerdata's record (as SoccerDiffusion's own databases hold
            // them) are not overwritten unless asked.
            rusqlite::Connection::open(&out)
                .unwrap()
                .execute_batch("DELETE FROM soccerdata_embedding")
                .unwrap();
            let refused = run(&weights, &[]);
            let err = String::from_utf8_lossy(&refused.stderr);
            assert!(
                !refused.status.success() && err.contains("--replace"),
                "{err}"
            );
            assert!(run(&weights, &["--replace"]).status.success());
        }
    }
}

/// The frames of an SQLite dataset's first recording as a backbone sees them (resized to
/// 224 x 224, RGB) in `dir/frames.u8`, and their `Image._id`s as JSON, for the Python
/// oracles.
fn frames_as_seen(db: &Path, ds: &Dataset, dir: &Path) -> (PathBuf, String) {
    let ids: Vec<i64> = {
        let conn = rusqlite::Connection::open(db).unwrap();
        let mut st = conn
            .prepare("SELECT _id FROM \"Image\" ORDER BY stamp, _id")
            .unwrap();
        st.query_map([], |r| r.get(0))
            .unwrap()
            .map(Result::unwrap)
            .collect()
    };
    let mut px = Vec::new();
    for f in 0..ds.recordings()[0].frame_times_ns.len() {
        let rgb = ds.frame_rgb(0, f as u32).unwrap();
        px.extend(soccerdata::frame::resize(&rgb, 224, 224).data);
    }
    let raw = dir.join("frames.u8");
    std::fs::write(&raw, &px).unwrap();
    (raw, serde_json::to_string(&ids).unwrap())
}

/// `embed --backbone dinov2-s14`: the stored features are the CLS tokens of
/// `transformers`' `Dinov2Model` with the same random weights (ViT-S/14's width, two
/// layers, `facebook/dinov2-small`'s 37 x 37 position grid, which 224 px frames resize
/// to 16 x 16), read with Python's sqlite3.
#[test]
fn embed_stores_the_cls_tokens_of_transformers_dinov2() {
    let dir = scratch("embed-dinov2");
    let weights = dir.join("dinov2.safetensors");
    common::torch_python(
        "check_dinov2.py",
        &["weights".as_ref(), weights.as_os_str()],
    );
    let mut fixture = soccerdata::synth::Fixture::new(dir.join("cam.mcap"));
    fixture.duration = 1.0;
    fixture.images = soccerdata::synth::ImageKind::Jpeg;
    soccerdata::synth::write_fixture(&fixture).unwrap();
    let out = dir.join("ds.sqlite");
    let (code, text) = import(&[
        "--profile",
        "bit-bots",
        "--format",
        "sqlite",
        "-o",
        out.to_str().unwrap(),
        fixture.output.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{text}");
    let o = bin()
        .arg("embed")
        .arg(&out)
        .args([
            "--backbone",
            "dinov2-s14",
            "--batch",
            "3",
            "--json",
            "--weights",
        ])
        .arg(&weights)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let report: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let ds = Dataset::open(&out).unwrap();
    let frames = ds.recordings()[0].frame_times_ns.len();
    assert!(frames >= 5, "{frames} frames");
    assert_eq!(
        (&report["frames"], &report["dims"]),
        (&frames.into(), &384.into()),
        "{report}"
    );
    let (raw, ids) = frames_as_seen(&out, &ds, &dir);
    common::torch_python(
        "check_dinov2.py",
        &[
            "check".as_ref(),
            weights.as_os_str(),
            out.as_os_str(),
            raw.as_os_str(),
            ids.as_ref(),
        ],
    );
    // ResNet-18 weights are not a DINOv2: refused, naming the file.
    let o = bin()
        .arg("embed")
        .arg(&out)
        .args(["--backbone", "dinov2-s14", "--weights"])
        .arg(dir.join("cam.mcap"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("cam.mcap"), "{err}");
}
