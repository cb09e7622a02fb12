//! Every input a fuzz target ever crashed on (`tests/fuzz-regressions/<target>/`), run
//! through the same target body: each must now return without panic, hang or huge
//! allocation.

use std::path::Path;

fn run(target: &str, f: fn(&[u8])) -> usize {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fuzz-regressions")
        .join(target);
    let Ok(entries) = std::fs::read_dir(&dir) else {
        return 0;
    };
    let mut n = 0;
    for e in entries.flatten() {
        let data = std::fs::read(e.path()).unwrap();
        f(&data);
        n += 1;
    }
    n
}

#[test]
fn crashing_inputs_no_longer_crash() {
    use soccerdata::fuzzing;
    // Several inputs made the decoder reserve gigabytes: cap this test process's address
    // space (this binary holds no other test) so such an allocation fails the test.
    let limit = libc::rlimit {
        rlim_cur: 3 << 30,
        rlim_max: 3 << 30,
    };
    // SAFETY: plain setrlimit on our own process.
    unsafe {
        libc::setrlimit(libc::RLIMIT_AS, &limit);
    }
    let n = run("msgdef", fuzzing::msgdef)
        + run("cdr", fuzzing::cdr)
        + run("bag", fuzzing::bag)
        + run("profile", fuzzing::profile);
    assert!(n >= 1, "no regression inputs found");
}
