//! The layering of docs/architecture.md, checked on the source: every `crate::` path in a
//! module of the library names only a module that its layer may use.

use std::collections::BTreeMap;
use std::path::Path;

/// The data model: plain types and pure functions every layer shares.
const DATA_MODEL: &[&str] = &[
    "faults",
    "frame",
    "huge_pages",
    "joints",
    "names",
    "orientation",
    "recording",
    "resample",
    "rng",
    "sqlite_file",
    "still",
];

/// What each layer above the data model may use besides it.
fn allowed() -> BTreeMap<&'static str, Vec<&'static str>> {
    let mut m: BTreeMap<&str, Vec<&str>> = BTreeMap::new();
    for d in DATA_MODEL {
        m.insert(d, vec![]);
    }
    m.insert("bag", vec![]);
    m.insert("store", vec![]);
    m.insert("synth", vec!["bag"]);
    m.insert("import", vec!["bag", "store"]);
    m.insert("window", vec!["store"]);
    m.insert("picture", vec!["window"]);
    m.insert("tools", vec!["bag", "picture", "store", "window"]);
    m.insert("model", vec!["bag", "import", "picture", "store", "window"]);
    m.insert("fuzzing", vec!["bag", "import"]);
    m.insert("ros2", vec!["bag", "import", "model"]);
    m
}

fn rust_files(dir: &Path, out: &mut Vec<std::path::PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap().flatten() {
        let p = e.path();
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

/// The module names after every `crate::` in code (comments left out).
fn crate_uses(text: &str) -> Vec<String> {
    let mut out = Vec::new();
    for line in text.lines() {
        let code = line.split("//").next().unwrap_or("");
        for (i, _) in code.match_indices("crate::") {
            let rest = &code[i + "crate::".len()..];
            let name: String = rest
                .chars()
                .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
                .collect();
            if name.is_empty() {
                // `crate::{a, b}`: every name in the braces.
                let inner = rest.trim_start_matches('{');
                let inner = inner.split('}').next().unwrap_or("");
                for part in inner.split(',') {
                    let n: String = part
                        .trim()
                        .chars()
                        .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
                        .collect();
                    if !n.is_empty() {
                        out.push(n);
                    }
                }
            } else {
                out.push(name);
            }
        }
    }
    out
}

#[test]
fn every_module_uses_only_the_layers_below_it() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files = Vec::new();
    rust_files(&src, &mut files);
    let allowed = allowed();
    let mut checked = 0;
    let mut wrong = Vec::new();
    for f in &files {
        let rel = f.strip_prefix(&src).unwrap();
        let top = rel
            .components()
            .next()
            .unwrap()
            .as_os_str()
            .to_string_lossy()
            .trim_end_matches(".rs")
            .to_string();
        if matches!(top.as_str(), "lib" | "main" | "cli") {
            continue;
        }
        let Some(may) = allowed.get(top.as_str()) else {
            panic!("{}: module {top} has no place in the layers", rel.display());
        };
        checked += 1;
        let text = std::fs::read_to_string(f).unwrap();
        for used in crate_uses(&text) {
            let ok =
                used == top || DATA_MODEL.contains(&used.as_str()) || may.contains(&used.as_str());
            if !ok {
                wrong.push(format!("{} uses crate::{used}", rel.display()));
            }
        }
    }
    assert!(
        checked > 40,
        "only {checked} files found under {}",
        src.display()
    );
    assert!(wrong.is_empty(), "layering broken:\n{}", wrong.join("\n"));
}

#[test]
fn the_checker_sees_grouped_and_plain_paths() {
    let uses = crate_uses(
        "use crate::{store, window::Batch};\nlet x = crate::import::f(); // crate::tools\n",
    );
    assert_eq!(uses, ["store", "window", "import"]);
}
