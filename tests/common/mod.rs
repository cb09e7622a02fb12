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
    python_of(interpreter(), script, args)
}

/// [`python`] with the PyTorch reference's interpreter ([`torch_interpreter`]).
pub fn torch_python(script: &str, args: &[&std::ffi::OsStr]) {
    python_of(torch_interpreter(), script, args)
}

fn python_of(interpreter: &Path, script: &str, args: &[&std::ffi::OsStr]) {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/python")
        .join(script);
    let out = std::process::Command::new(interpreter)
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

/// The Python of the interop scripts: a venv under `target/tmp` holding
/// `tests/python/requirements.txt`, made on first use (from the package registry) and kept
/// while that file is unchanged, so `cargo test` needs nothing installed by hand.
pub fn interpreter() -> &'static Path {
    static PYTHON: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();
    PYTHON.get_or_init(|| venv("python-venv", "tests/python/requirements.txt"))
}

/// The Python of the PyTorch reference (`bench/torch-requirements.txt`, about 5 GB), made
/// as `interpreter`'s.
pub fn torch_interpreter() -> &'static Path {
    static PYTHON: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();
    PYTHON.get_or_init(|| venv("torch-venv", "bench/torch-requirements.txt"))
}

/// `target/tmp/NAME` holding the requirements file at `requirements` (relative to the
/// crate), installed unless an earlier install of the same file is there; its python.
fn venv(name: &str, requirements: &str) -> PathBuf {
    let requirements = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(requirements);
    let wanted = std::fs::read(&requirements).unwrap();
    let venv = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(name);
    let (python, stamp) = (venv.join("bin/python3"), venv.join("requirements.txt"));
    if python.is_file() && std::fs::read(&stamp).ok() == Some(wanted.clone()) {
        return python;
    }
    // Built aside and renamed into place, so an interrupted install is never taken.
    let partial = venv.with_extension(format!("partial-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&partial);
    // pip unpacks in TMPDIR and caches every wheel in ~/.cache: torch's ~5 GB would be
    // there twice more. Its scratch goes beside the venv (removed after) and no cache is
    // kept, so the install needs the disk once, on the target's filesystem.
    let scratch = venv.with_extension(format!("scratch-{}", std::process::id()));
    std::fs::create_dir_all(&scratch).unwrap();
    let step = |program: &Path, args: &[&std::ffi::OsStr]| {
        let out = std::process::Command::new(program)
            .args(args)
            .env("TMPDIR", &scratch)
            .output()
            .unwrap_or_else(|e| panic!("{}: {e}", program.display()));
        assert!(
            out.status.success(),
            "making the test venv: {} {args:?}: {}",
            program.display(),
            String::from_utf8_lossy(&out.stderr)
        );
    };
    step(
        Path::new("python3"),
        &["-m".as_ref(), "venv".as_ref(), partial.as_os_str()],
    );
    let pip = [
        "-m",
        "pip",
        "install",
        "--quiet",
        "--disable-pip-version-check",
        "--no-cache-dir",
        "-r",
    ];
    let mut args: Vec<&std::ffi::OsStr> = pip.iter().map(|a| a.as_ref()).collect();
    args.push(requirements.as_os_str());
    step(&partial.join("bin/python3"), &args);
    let _ = std::fs::remove_dir_all(&scratch);
    std::fs::write(partial.join("requirements.txt"), &wanted).unwrap();
    let _ = std::fs::remove_dir_all(&venv);
    std::fs::rename(&partial, &venv).unwrap();
    python
}

/// Runs the `soccerdata` binary; fails the test unless it succeeds; returns its stdout.
pub fn cli(args: &[&str]) -> String {
    cli_in(Path::new("."), args)
}

/// [`cli`] in the working directory `dir`.
pub fn cli_in(dir: &Path, args: &[&str]) -> String {
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_soccerdata"))
        .args(args)
        .current_dir(dir)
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

/// Rewrites an MCAP bag message for message; `edit` may replace the payload of each message
/// published after `after` (ns).
pub fn rewrite_after(
    src: &Path,
    dst: &Path,
    after: u64,
    edit: impl Fn(&soccerdata::bag::Topic, &[u8]) -> Option<Vec<u8>>,
) {
    use std::collections::BTreeMap;
    let bag = soccerdata::bag::Bag::open(src).unwrap();
    let file = soccerdata::bag::McapFile::open(src).unwrap();
    let mut w = mcap::WriteOptions::new()
        .profile("ros2")
        .create(std::io::BufWriter::new(std::fs::File::create(dst).unwrap()))
        .unwrap();
    let mut schemas = BTreeMap::new();
    let mut channels = BTreeMap::new();
    let mut topic_of = BTreeMap::new();
    file.walk(&mut |_, rec| {
        use mcap::records::Record;
        match rec {
            Record::Schema { header, data } => {
                schemas.insert(
                    header.id,
                    w.add_schema(&header.name, &header.encoding, &data).unwrap(),
                );
            }
            Record::Channel(c) => {
                channels.insert(
                    c.id,
                    w.add_channel(
                        schemas[&c.schema_id],
                        &c.topic,
                        &c.message_encoding,
                        &c.metadata,
                    )
                    .unwrap(),
                );
                topic_of.insert(c.id, c.topic.clone());
            }
            Record::Message { header, data } => {
                let topic = bag.topic(&topic_of[&header.channel_id]).unwrap();
                let payload = match header.publish_time > after {
                    true => edit(topic, &data).unwrap_or_else(|| data.to_vec()),
                    false => data.to_vec(),
                };
                let header = mcap::records::MessageHeader {
                    channel_id: channels[&header.channel_id],
                    ..header
                };
                w.write_to_known_channel(&header, &payload).unwrap();
            }
            _ => {}
        }
        Ok(soccerdata::bag::Flow::Continue)
    })
    .unwrap();
    w.finish().unwrap();
}

/// Runs `script` (bash) in `dir` inside a fresh network namespace with loopback up (with
/// multicast, for DDS discovery), so nothing leaves the machine; bounded by `seconds`, so a
/// DDS that never matches fails the test rather than hanging it. On failure, every `*.err`
/// file the script left in `dir` is shown.
pub fn in_netns(dir: &Path, script: &str, seconds: u32) {
    let full =
        format!("set -euo pipefail\nip link set lo up\nip link set lo multicast on\n{script}");
    let o = std::process::Command::new("timeout")
        .args([&seconds.to_string(), "unshare", "-rn", "bash", "-c", &full])
        .current_dir(dir)
        .output()
        .expect("unshare runs (util-linux)");
    if !o.status.success() {
        let mut logs = String::new();
        let mut errs: Vec<PathBuf> = std::fs::read_dir(dir)
            .map(|d| d.flatten().map(|e| e.path()).collect())
            .unwrap_or_default();
        errs.retain(|p| p.extension().is_some_and(|e| e == "err"));
        errs.sort();
        for p in errs {
            let text = std::fs::read_to_string(&p).unwrap_or_default();
            logs += &format!("\n{}: {text}", p.display());
        }
        panic!(
            "the namespace script failed: {}{}{logs}",
            String::from_utf8_lossy(&o.stdout),
            String::from_utf8_lossy(&o.stderr)
        );
    }
}

/// A JSON file, parsed.
pub fn read_json(path: &Path) -> J {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}: {text}", path.display()))
}
