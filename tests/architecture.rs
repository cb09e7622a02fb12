//! The layering of docs/architecture.md, checked on the source: every `crate::` path in a
//! module of the library names only a module that its layer may use.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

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
    m.insert("lerobot", vec!["store"]);
    m.insert("model", vec!["bag", "import", "picture", "store", "window"]);
    m.insert("fuzzing", vec!["bag", "import"]);
    m.insert("ros2", vec!["bag", "import", "model"]);
    m
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap().flatten() {
        let p = e.path();
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

/// Every Rust file under `dir` (from the crate's root): the module it belongs to (its first
/// path component below `dir`), its path below `dir`, and its text.
fn sources(dir: &str) -> Vec<(String, PathBuf, String)> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join(dir);
    let mut files = Vec::new();
    rust_files(&root, &mut files);
    files
        .iter()
        .map(|f| {
            let rel = f.strip_prefix(&root).unwrap().to_path_buf();
            let module = rel
                .components()
                .next()
                .unwrap()
                .as_os_str()
                .to_string_lossy();
            let module = module.trim_end_matches(".rs").to_string();
            (module, rel, std::fs::read_to_string(f).unwrap())
        })
        .collect()
}

/// The text after each `prefix` in code (comments left out).
fn after<'a>(text: &'a str, prefix: &'a str) -> impl Iterator<Item = &'a str> + 'a {
    text.lines().flat_map(move |line| {
        let code = line.split("//").next().unwrap_or("");
        code.match_indices(prefix)
            .map(move |(i, _)| &code[i + prefix.len()..])
    })
}

/// The identifier `s` starts with.
fn ident(s: &str) -> String {
    s.chars()
        .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
        .collect()
}

/// The module names after every `crate::` in code (comments left out).
fn crate_uses(text: &str) -> Vec<String> {
    let mut out = Vec::new();
    for rest in after(text, "crate::") {
        let name = ident(rest);
        if name.is_empty() {
            // `crate::{a, b}`: every name in the braces.
            let inner = rest.trim_start_matches('{');
            let inner = inner.split('}').next().unwrap_or("");
            out.extend(
                inner
                    .split(',')
                    .map(|p| ident(p.trim()))
                    .filter(|n| !n.is_empty()),
            );
        } else {
            out.push(name);
        }
    }
    out
}

#[test]
fn every_module_uses_only_the_layers_below_it() {
    let allowed = allowed();
    let mut checked = 0;
    let mut wrong = Vec::new();
    for (top, rel, text) in sources("src") {
        if matches!(top.as_str(), "lib" | "main" | "cli") {
            continue;
        }
        let Some(may) = allowed.get(top.as_str()) else {
            panic!("{}: module {top} has no place in the layers", rel.display());
        };
        checked += 1;
        for used in crate_uses(&text) {
            let ok =
                used == top || DATA_MODEL.contains(&used.as_str()) || may.contains(&used.as_str());
            if !ok {
                wrong.push(format!("{} uses crate::{used}", rel.display()));
            }
        }
    }
    assert!(checked > 40, "only {checked} files found under src/");
    assert!(wrong.is_empty(), "layering broken:\n{}", wrong.join("\n"));
}

/// `model/`'s rooms (docs/architecture.md), bottom to top, and what each may use besides
/// itself and the module's lobby (`model/mod.rs`: errors, devices, progress). `embed.rs` is
/// a room of one file.
fn model_rooms() -> BTreeMap<&'static str, Vec<&'static str>> {
    let mut m: BTreeMap<&str, Vec<&str>> = BTreeMap::new();
    m.insert("kernels", vec![]);
    m.insert("diffusion", vec!["kernels"]);
    m.insert("network", vec!["kernels", "diffusion"]);
    m.insert("inference", vec!["kernels", "diffusion", "network"]);
    let below_policy = vec!["kernels", "diffusion", "network", "inference"];
    m.insert("policy", below_policy.clone());
    m.insert("embed", below_policy.clone());
    let above = [below_policy, vec!["policy"]].concat();
    m.insert("training", above.clone());
    m.insert("engine", above);
    m
}

/// The rooms named after every `crate::model::` in code (comments left out); `super::` in a
/// room's file stays in that room, and the lobby's items (`ModelError`, `cpu()`) are no room.
fn model_uses(text: &str) -> Vec<String> {
    after(text, "crate::model::")
        .map(|rest| (ident(rest), rest))
        .filter(|(name, rest)| {
            name.starts_with(|c: char| c.is_ascii_lowercase())
                && rest[name.len()..].starts_with("::")
        })
        .map(|(name, _)| name)
        .collect()
}

#[test]
fn every_room_of_the_model_uses_only_the_rooms_below_it() {
    let rooms = model_rooms();
    let mut wrong = Vec::new();
    let mut checked = 0;
    for (room, rel, text) in sources("src/model") {
        if room == "mod" {
            continue;
        }
        let Some(may) = rooms.get(room.as_str()) else {
            panic!(
                "src/model/{}: {room} is not one of model's rooms",
                rel.display()
            );
        };
        checked += 1;
        for used in model_uses(&text) {
            if used != room && !may.contains(&used.as_str()) {
                wrong.push(format!(
                    "src/model/{} uses crate::model::{used}",
                    rel.display()
                ));
            }
        }
    }
    assert!(checked > 30, "only {checked} files found under src/model/");
    assert!(
        wrong.is_empty(),
        "model's rooms broken:\n{}",
        wrong.join("\n")
    );
}

#[test]
fn the_model_checker_sees_rooms_but_not_the_lobby() {
    let uses = model_uses(
        "use crate::model::network::net::X;\nlet e = crate::model::ModelError::Io; crate::model::cpu();\n// crate::model::training::x\n",
    );
    assert_eq!(uses, ["network"]);
}

#[test]
fn the_checker_sees_grouped_and_plain_paths() {
    let uses = crate_uses(
        "use crate::{store, window::Batch};\nlet x = crate::import::f(); // crate::tools\n",
    );
    assert_eq!(uses, ["store", "window", "import"]);
}
