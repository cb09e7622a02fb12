//! Deterministic crash points for the kill tests: with `SOCCERDATA_CRASH_AT=NAME:N` the
//! process SIGKILLs itself the N-th time it passes crash point NAME (`*` counts every point).
//! Only with the `test-support` feature (the tests turn it on); otherwise a crash point is
//! nothing at all.

#[cfg(feature = "test-support")]
pub use armed::point;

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
