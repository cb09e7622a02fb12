//! The inference step's threads: the caller and one helper for each other core of rayon's
//! pool, which stay awake between the step's ~150 parallel products.
//!
//! A paper-size step is ~150 products of 10-72 rows, 50-150 us each, with a few us of
//! norms and attention between them. On rayon's pool an idle worker sleeps after ~35 us
//! of finding nothing, and waking it (a futex and the scheduler) takes about as long as a
//! product: the second core joined late or not at all, and the step's time moved with how
//! the wake-ups fell. Here a helper spins on one word while it waits, for up to
//! [`SPIN`] after its last part (a step is over long before; at 50 Hz the next one comes
//! 5-10 ms later), and only then parks. The cost is that core's cycles during the spin.
//!
//! Work is handed out as numbered parts claimed from one counter, so a helper that arrives
//! late (or not at all, parked) takes fewer of them: the caller never waits for a helper
//! to arrive, only for the parts already claimed to finish.

use std::any::Any;
use std::cell::UnsafeCell;
use std::panic::{catch_unwind, resume_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Condvar, Mutex, OnceLock};
use std::time::{Duration, Instant};

/// How long a helper spins after its last part before it parks.
const SPIN: Duration = Duration::from_millis(2);

/// A call's parts, with its borrow's lifetime erased while it is published.
type Job = dyn Fn(usize) + Sync;

/// What the caller and the helpers share.
struct Shared {
    /// The current call in the high 32 bits, its number of parts in the next 16 and the
    /// next unclaimed part in the low 16: a claim is one compare-and-swap, which fails once
    /// a later call has been published, so a late helper never runs a part of a call that
    /// has returned.
    ticket: AtomicU64,
    /// The current call's parts. Written by the caller only while no part is claimed and
    /// unfinished; read by a helper only after it claimed a part of the current call.
    job: UnsafeCell<*const Job>,
    /// Parts of the current call finished.
    done: AtomicUsize,
    /// The first panic of a part on a helper, for the caller to resume.
    panic: Mutex<Option<Box<dyn Any + Send>>>,
    /// Whether a call is under way (a second caller, or a part calling in, runs alone).
    busy: AtomicBool,
    /// Helpers parked, and what they park on.
    parked: AtomicUsize,
    bell: (Mutex<()>, Condvar),
}

// SAFETY: `job` is accessed only under the protocol documented on it, and the closure it
// points to is `Sync`.
unsafe impl Sync for Shared {}

/// The caller plus helper threads, for the whole process.
pub(crate) struct Team {
    shared: &'static Shared,
    helpers: usize,
}

impl Team {
    /// The process's team: one helper for each of rayon's threads beyond the caller's.
    pub(crate) fn get() -> &'static Team {
        static TEAM: OnceLock<Team> = OnceLock::new();
        TEAM.get_or_init(|| Team::start(rayon::current_num_threads().saturating_sub(1)))
    }

    fn start(helpers: usize) -> Team {
        let shared: &'static Shared = Box::leak(Box::new(Shared {
            ticket: AtomicU64::new(0),
            job: UnsafeCell::new(&|_| {}),
            done: AtomicUsize::new(0),
            panic: Mutex::new(None),
            busy: AtomicBool::new(false),
            parked: AtomicUsize::new(0),
            bell: (Mutex::new(()), Condvar::new()),
        }));
        // A helper that cannot be spawned is one fewer: its parts go to the others.
        let mut spawned = 0;
        for i in 0..helpers {
            let helper = std::thread::Builder::new().name(format!("soccerdata-team-{i}"));
            if helper.spawn(move || help(shared)).is_ok() {
                spawned += 1;
            }
        }
        Team {
            shared,
            helpers: spawned,
        }
    }

    /// Runs `f(i)` for every `i` in `0..parts`, shared out among the caller and the
    /// helpers; returns when every part is done (resuming the first part's panic, if one
    /// panicked). Parts run alone on the caller when there is one part, no helper, or a
    /// call already under way (from another thread, or from inside a part).
    pub(crate) fn for_each(&self, parts: usize, f: &(dyn Fn(usize) + Sync)) {
        let s = self.shared;
        if !(2..=PARTS).contains(&parts)
            || self.helpers == 0
            || s.busy
                .compare_exchange(false, true, Ordering::Acquire, Ordering::Relaxed)
                .is_err()
        {
            (0..parts).for_each(f);
            return;
        }
        // SAFETY: `busy` is ours and every part of the previous call is done, so no helper
        // reads `job` now. The erased lifetime outlives every use: a helper calls `f` only
        // for a part it claimed, and this call waits below for every part to be done.
        unsafe {
            *s.job.get() = std::mem::transmute::<&(dyn Fn(usize) + Sync), &'static Job>(f);
        }
        s.done.store(0, Ordering::Relaxed);
        let call = ((s.ticket.load(Ordering::Relaxed) >> 32) + 1) & 0xffff_ffff;
        s.ticket
            .store(call << 32 | (parts as u64) << 16, Ordering::SeqCst);
        if s.parked.load(Ordering::SeqCst) > 0 {
            let _bell = s.bell.0.lock().unwrap_or_else(|e| e.into_inner());
            s.bell.1.notify_all();
        }
        let mut panic = None;
        while let Some(i) = claim(s, call) {
            if let Err(p) = catch_unwind(AssertUnwindSafe(|| f(i))) {
                panic.get_or_insert(p);
            }
            s.done.fetch_add(1, Ordering::Release);
        }
        while s.done.load(Ordering::Acquire) < parts {
            std::hint::spin_loop();
        }
        let helper_panic = s.panic.lock().unwrap_or_else(|e| e.into_inner()).take();
        s.busy.store(false, Ordering::Release);
        if let Some(p) = panic.or(helper_panic) {
            resume_unwind(p);
        }
    }
}

/// Parts a call may have (the ticket's 16 bits).
const PARTS: usize = 0xffff;

/// The next part of call `call`, if that call is still the current one and has parts left.
fn claim(s: &Shared, call: u64) -> Option<usize> {
    let mut t = s.ticket.load(Ordering::Acquire);
    loop {
        let (next, parts) = (t & 0xffff, (t >> 16) & 0xffff);
        if t >> 32 != call || next >= parts {
            return None;
        }
        match s
            .ticket
            .compare_exchange_weak(t, t + 1, Ordering::AcqRel, Ordering::Acquire)
        {
            Ok(_) => return Some(next as usize),
            Err(now) => t = now,
        }
    }
}

/// A helper's life: wait for a call (spinning, then parked), take its parts, repeat.
fn help(s: &'static Shared) {
    let mut seen = 0u64;
    let mut idle = Instant::now();
    loop {
        let call = s.ticket.load(Ordering::Acquire) >> 32;
        if call == seen {
            if idle.elapsed() < SPIN {
                for _ in 0..64 {
                    std::hint::spin_loop();
                }
                continue;
            }
            let guard = s.bell.0.lock().unwrap_or_else(|e| e.into_inner());
            s.parked.fetch_add(1, Ordering::SeqCst);
            let guard = s
                .bell
                .1
                .wait_while(guard, |_| s.ticket.load(Ordering::SeqCst) >> 32 == seen)
                .unwrap_or_else(|e| e.into_inner());
            s.parked.fetch_sub(1, Ordering::SeqCst);
            drop(guard);
            continue;
        }
        seen = call;
        while let Some(i) = claim(s, call) {
            // SAFETY: a claimed part keeps its call running (the caller waits for it to
            // be done), so `job` holds this call's closure and it is alive.
            let f = unsafe { &**s.job.get() };
            if let Err(p) = catch_unwind(AssertUnwindSafe(|| f(i))) {
                s.panic
                    .lock()
                    .unwrap_or_else(|e| e.into_inner())
                    .get_or_insert(p);
            }
            s.done.fetch_add(1, Ordering::Release);
        }
        idle = Instant::now();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every part runs exactly once, over many calls back to back, with calls from inside a
    /// part and from a second thread at the same time.
    #[test]
    fn every_part_runs_once() {
        let team = Team::start(1);
        let counts: Vec<AtomicUsize> = (0..97).map(|_| AtomicUsize::new(0)).collect();
        std::thread::scope(|scope| {
            for _ in 0..2 {
                scope.spawn(|| {
                    for round in 0..500 {
                        let parts = 1 + round % counts.len();
                        team.for_each(parts, &|i| {
                            counts[i].fetch_add(1, Ordering::Relaxed);
                            if i == 0 && round % 7 == 0 {
                                team.for_each(3, &|_| {});
                            }
                        });
                    }
                });
            }
        });
        let expect = |i: usize| 2 * (0..500).filter(|r| 1 + r % counts.len() > i).count();
        for (i, c) in counts.iter().enumerate() {
            assert_eq!(c.load(Ordering::Relaxed), expect(i), "part {i}");
        }
    }
}
