//! Embeds the `.msg` files under `schemas/ros2/` so `.db3` bags decode without a source tree.

use std::fmt::Write;
use std::path::Path;

fn collect(dir: &Path, out: &mut Vec<(String, String)>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    let mut entries: Vec<_> = entries.flatten().map(|e| e.path()).collect();
    entries.sort();
    for path in entries {
        if path.is_dir() {
            collect(&path, out);
        } else if path.extension().is_some_and(|e| e == "msg") {
            // schemas/ros2/<pkg>/msg/<Type>.msg
            let ty = path
                .file_stem()
                .and_then(|s| s.to_str())
                .unwrap_or_default();
            let pkg = path
                .parent()
                .and_then(|p| p.parent())
                .and_then(|p| p.file_name())
                .and_then(|s| s.to_str())
                .unwrap_or_default();
            let abs = std::fs::canonicalize(&path).expect("schema path");
            out.push((format!("{pkg}/{ty}"), abs.display().to_string()));
        }
    }
}

/// Compiles the libjpeg shim (`src/frame/libjpeg.c`) when the system has libjpeg's header
/// (Debian: `libjpeg-dev`, libjpeg-turbo), and sets `cfg(libjpeg)`; without it, frames go
/// through the pure-Rust `jpeg-encoder` (about 3x slower here). `SOCCERDATA_NO_LIBJPEG=1`
/// builds without it where the library is installed.
fn libjpeg() {
    println!("cargo:rustc-check-cfg=cfg(libjpeg)");
    println!("cargo:rerun-if-changed=src/frame/libjpeg.c");
    println!("cargo:rerun-if-env-changed=SOCCERDATA_NO_LIBJPEG");
    if std::env::var_os("SOCCERDATA_NO_LIBJPEG").is_some() {
        return;
    }
    let built = cc::Build::new()
        .file("src/frame/libjpeg.c")
        .opt_level(2)
        .cargo_warnings(false)
        .try_compile("soccerdata_libjpeg");
    if built.is_ok() {
        println!("cargo:rustc-link-lib=jpeg");
        println!("cargo:rustc-cfg=libjpeg");
    }
}

fn main() {
    libjpeg();
    let root = Path::new("schemas/ros2");
    println!("cargo:rerun-if-changed=schemas/ros2");
    let mut files = Vec::new();
    collect(root, &mut files);
    let mut code = String::from("pub static EMBEDDED: &[(&str, &str)] = &[\n");
    for (name, path) in files {
        writeln!(code, "    ({name:?}, include_str!({path:?})),").unwrap();
    }
    code.push_str("];\n");
    let out = Path::new(&std::env::var("OUT_DIR").unwrap()).join("embedded_msgs.rs");
    std::fs::write(out, code).unwrap();
}
