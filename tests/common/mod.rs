//! Helpers shared by the integration tests.
#![allow(dead_code)]

use std::path::{Path, PathBuf};

use serde_json::Value as J;

/// `../shared/fixtures/...`: inputs written by independent tools.
pub fn shared(rel: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../shared/fixtures")
        .join(rel)
}

/// A scratch directory unique to one test.
pub fn scratch(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Where two JSON values differ, if they do: numbers must agree in kind (integer or float)
/// and floats bit for bit.
pub fn json_diff(path: &str, a: &J, b: &J) -> Option<String> {
    match (a, b) {
        (J::Number(x), J::Number(y)) => {
            let same = if x.is_f64() || y.is_f64() {
                x.is_f64()
                    && y.is_f64()
                    && x.as_f64().map(f64::to_bits) == y.as_f64().map(f64::to_bits)
            } else {
                x == y
            };
            (!same).then(|| format!("{path}: {x} != {y}"))
        }
        (J::Array(x), J::Array(y)) => {
            if x.len() != y.len() {
                return Some(format!("{path}: length {} != {}", x.len(), y.len()));
            }
            x.iter()
                .zip(y)
                .enumerate()
                .find_map(|(i, (p, q))| json_diff(&format!("{path}[{i}]"), p, q))
        }
        (J::Object(x), J::Object(y)) => {
            let kx: Vec<_> = x.keys().collect();
            let ky: Vec<_> = y.keys().collect();
            if kx != ky {
                return Some(format!("{path}: keys {kx:?} != {ky:?}"));
            }
            x.iter()
                .find_map(|(k, v)| json_diff(&format!("{path}.{k}"), v, &y[k]))
        }
        _ => (a != b).then(|| format!("{path}: {a} != {b}")),
    }
}

/// The `.messages.ndjson` ground truth beside a bag.
pub fn ground_truth(path: &std::path::Path) -> Vec<J> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

/// Every message of a bag as `cat --json` prints it.
pub fn cat(bag: &soccerdata::bag::Bag) -> Vec<J> {
    use soccerdata::bag::{BagError, BytesAs, Filter, Flow};
    let mut out = Vec::new();
    bag.read(&Filter::default(), |m| {
        out.push(serde_json::json!({
            "topic": m.topic.name,
            "schema": m.topic.type_name,
            "log_time": m.log_time,
            "publish_time": m.publish_time,
            "sequence": m.sequence,
            "msg": m.decode()?.to_json(BytesAs::Digest),
        }));
        Ok::<_, BagError>(Flow::Continue)
    })
    .unwrap();
    out
}

/// Runs `tests/python/<script>` with `args`; fails the test with its output unless it passes.
pub fn python(script: &str, args: &[&std::ffi::OsStr]) {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/python")
        .join(script);
    let out = std::process::Command::new("python3")
        .arg(path)
        .args(args)
        .output()
        .expect("python3 runs");
    assert!(
        out.status.success(),
        "{script}: {}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Runs the `soccerdata` binary; fails the test unless it succeeds; returns its stdout.
pub fn cli(args: &[&str]) -> String {
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_soccerdata"))
        .args(args)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// Writes the generated bags and imports them into `dir/ds` through the CLI.
pub fn import_fixtures(dir: &Path, bags: &[soccerdata::synth::Fixture]) -> PathBuf {
    let out = dir.join("ds");
    let mut args: Vec<String> = ["import", "--profile", "bit-bots", "-o"]
        .map(String::from)
        .to_vec();
    args.push(out.display().to_string());
    for b in bags {
        soccerdata::synth::write_fixture(b).unwrap();
        args.push(b.output.display().to_string());
    }
    cli(&args.iter().map(String::as_str).collect::<Vec<_>>());
    out
}
