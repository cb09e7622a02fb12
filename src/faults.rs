//! Deterministic faults for the tests: with `SOCCERDATA_CRASH_AT=NAME:N` the process
//! SIGKILLs itself the N-th time it passes crash point NAME (`*` counts every point); with
//! `SOCCERDATA_FAIL_AT=NAME:N:K` the K passes of failure point NAME from the N-th on fail.
//! Only with the `test-support` feature (the tests turn it on); otherwise a crash point is
//! nothing at all and a failure point never fails.

#[cfg(feature = "test-support")]
pub use armed::{fails, point};

/// Whether failure point `name` on `subject` (its plan's NAME is `name:subject`) fails
/// this time.
#[cfg(not(feature = "test-support"))]
#[inline(always)]
pub fn fails(_name: &str, _subject: &str) -> bool {
    false
}

/// A place where a crash must leave every earlier result intact.
#[cfg(not(feature = "test-support"))]
#[inline(always)]
pub fn point(_name: &str) {}

#[cfg(feature = "test-support")]
mod armed {

    use std::sync::atomic::{AtomicU64, Ordering};
    use std::sync::OnceLock;

    static PLAN: OnceLock<Option<(String, u64)>> = OnceLock::new();
    static PASSED: AtomicU64 = AtomicU64::new(0);
    static FAIL_PLAN: OnceLock<Option<(String, u64, u64)>> = OnceLock::new();
    static FAIL_PASSED: AtomicU64 = AtomicU64::new(0);

    /// Whether failure point `name` on `subject` fails this time.
    pub fn fails(name: &str, subject: &str) -> bool {
        let plan = FAIL_PLAN.get_or_init(|| {
            let v = std::env::var("SOCCERDATA_FAIL_AT").ok()?;
            let mut parts = v.rsplitn(3, ':');
            let k = parts.next()?.parse().ok()?;
            let n = parts.next()?.parse().ok()?;
            Some((parts.next()?.to_string(), n, k))
        });
        let Some((want, n, k)) = plan else {
            return false;
        };
        if want.strip_prefix(name).and_then(|s| s.strip_prefix(':')) != Some(subject) {
            return false;
        }
        let pass = FAIL_PASSED.fetch_add(1, Ordering::Relaxed) + 1;
        (*n..*n + *k).contains(&pass)
    }

    fn plan() -> &'static Option<(String, u64)> {
        PLAN.get_or_init(|| {
            let v = std::env::var("SOCCERDATA_CRASH_AT").ok()?;
            let (name, n) = v.rsplit_once(':')?;
            Some((name.to_string(), n.parse().ok()?))
        })
    }

    /// A place where a crash must leave every earlier result intact.
    pub fn point(name: &str) {
        if let Some((want, n)) = plan() {
            if (want == "*" || want == name) && PASSED.fetch_add(1, Ordering::Relaxed) + 1 == *n {
                // SAFETY: signalling our own process; nothing runs after this.
                unsafe {
                    libc::kill(libc::getpid(), libc::SIGKILL);
                }
            }
        }
    }
}
