//! The Python package (`python/`): its wheel built by maturin, as `pip install ./python`
//! builds it, installed into a scratch folder, and its pytest suite (`python/tests`) run
//! with torch against this build's CLI, whose `window`, `sample` and `stats` JSON are the
//! oracles of every field.

use crate::common;

use std::path::{Path, PathBuf};
use std::process::Command;

fn run(c: &mut Command) -> String {
    let out = c.output().unwrap_or_else(|e| panic!("{c:?}: {e}"));
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "{c:?}:\n{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    stdout
}

#[test]
fn the_python_package_builds_installs_and_passes_its_tests() {
    let python = common::torch_interpreter();
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let scratch = common::scratch("python-package");
    let wheels = scratch.join("wheels");
    // The tests' profile and features: the library and the dependencies built for these
    // tests are taken as they are, and only pyo3, numpy and the module itself compile.
    run(Command::new(python)
        .args(["-m", "maturin", "build", "--quiet", "--profile", "dev"])
        .args(["--features", "soccerdata/test-support", "--manifest-path"])
        .arg(root.join("python/Cargo.toml"))
        .arg("--interpreter")
        .arg(python)
        .arg("--out")
        .arg(&wheels));
    let wheel: Vec<PathBuf> = std::fs::read_dir(&wheels)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "whl"))
        .collect();
    assert_eq!(wheel.len(), 1, "{wheel:?}");
    let site = scratch.join("site");
    run(Command::new(python)
        .args(["-m", "pip", "install", "--quiet", "--no-deps", "--no-index"])
        .args(["--disable-pip-version-check", "--target"])
        .arg(&site)
        .arg(&wheel[0]));
    // From the scratch folder, so `python/soccerdata` (the sources, without the compiled
    // module) is not what `import soccerdata` finds.
    let report = run(Command::new(python)
        .args(["-m", "pytest", "-q", "-p", "no:cacheprovider"])
        .arg(root.join("python/tests"))
        .current_dir(&scratch)
        .env("PYTHONPATH", &site)
        .env("SOCCERDATA_BIN", env!("CARGO_BIN_EXE_soccerdata"))
        .env(
            "SOCCERDIFFUSION_DB",
            common::shared("soccerdiffusion/bitbots_raw_2s.sqlite3"),
        ));
    eprintln!("{report}");
    assert!(report.contains(" passed"), "{report}");
    assert!(!report.contains("skipped"), "{report}");
}
