//! `.msg` definitions for bags that carry none (rosbag2 `.db3`): the ones shipped in
//! `schemas/ros2/` (embedded at build time) plus any `--msg-path` directories.

use std::path::{Path, PathBuf};

use super::Registry;

mod embedded {
    include!(concat!(env!("OUT_DIR"), "/embedded_msgs.rs"));
}

/// A registry of every definition found, user paths first (so they override shipped ones).
#[derive(Debug, Clone)]
pub struct MsgLibrary {
    pub registry: Registry,
    /// Definitions that failed to parse, with why: reported when a type needs them.
    pub broken: Vec<(String, String)>,
    /// The source text of every definition, by normalised name (first one wins).
    texts: std::collections::HashMap<String, String>,
}

impl MsgLibrary {
    pub fn with_paths(paths: &[PathBuf]) -> Self {
        let mut lib = MsgLibrary {
            registry: Registry::default(),
            broken: Vec::new(),
            texts: std::collections::HashMap::new(),
        };
        for dir in paths {
            let mut found = Vec::new();
            scan(dir, &mut found);
            for (name, path) in found {
                match std::fs::read_to_string(&path) {
                    Ok(text) => lib.add(&name, &text),
                    Err(e) => lib.broken.push((name, format!("{}: {e}", path.display()))),
                }
            }
        }
        for (name, text) in embedded::EMBEDDED {
            lib.add(name, text);
        }
        lib
    }

    /// Adds (or, when `name` is already known, ignores) one definition.
    pub fn add(&mut self, name: &str, text: &str) {
        let key = super::normalize_type_name(name);
        if self.texts.contains_key(&key) {
            return;
        }
        match self.registry.add_msg_text(name, text) {
            Ok(()) => {
                self.texts.insert(key, text.to_string());
            }
            Err(e) => self.broken.push((name.to_string(), e.to_string())),
        }
    }

    /// Replaces the definition of `name` (a team's other layout of a type).
    pub fn replace(&mut self, name: &str, text: &str) -> Result<(), super::BagError> {
        let key = super::normalize_type_name(name);
        let def = super::parse_msg(&key, text)?;
        self.registry.replace(def);
        self.texts.insert(key, text.to_string());
        Ok(())
    }

    /// rosbag2's concatenated schema text for `root`: its definition, then one
    /// `MSG: pkg/Type` section per type it depends on, as `ros2 bag record` writes it.
    pub fn schema_text(&self, root: &str) -> Result<String, super::BagError> {
        self.registry.check_closed(root)?;
        let root = super::normalize_type_name(root);
        let mut out = self.texts[&root].clone();
        let mut seen = std::collections::HashSet::from([root.clone()]);
        let mut stack = vec![root];
        let mut order = Vec::new();
        while let Some(name) = stack.pop() {
            let def = self.registry.get(&name).expect("checked closed");
            for f in def.fields.iter().rev() {
                if let super::FieldType::Message(m) = &f.ty {
                    if seen.insert(m.clone()) {
                        order.push(m.clone());
                        stack.push(m.clone());
                    }
                }
            }
        }
        for name in order {
            if !out.ends_with('\n') {
                out.push('\n');
            }
            out.push_str(&"=".repeat(80));
            out.push_str(&format!("\nMSG: {name}\n"));
            out.push_str(&self.texts[&name]);
        }
        Ok(out)
    }
}

/// Finds `<pkg>/msg/<Type>.msg` (or `<pkg>/<Type>.msg`) under `dir`.
fn scan(dir: &Path, out: &mut Vec<(String, PathBuf)>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        tracing::warn!("--msg-path {}: not a readable directory", dir.display());
        return;
    };
    let mut entries: Vec<_> = entries.flatten().map(|e| e.path()).collect();
    entries.sort();
    for path in entries {
        if path.is_dir() {
            scan(&path, out);
            continue;
        }
        if path.extension().is_none_or(|e| e != "msg") {
            continue;
        }
        let ty = path
            .file_stem()
            .and_then(|s| s.to_str())
            .unwrap_or_default();
        let mut parent = path.parent();
        if parent
            .and_then(|p| p.file_name())
            .is_some_and(|n| n == "msg")
        {
            parent = parent.and_then(|p| p.parent());
        }
        if let Some(pkg) = parent.and_then(|p| p.file_name()).and_then(|s| s.to_str()) {
            out.push((format!("{pkg}/{ty}"), path.clone()));
        }
    }
}
