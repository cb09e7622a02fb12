//! Executing predicted trajectories with delay compensation (DESIGN §8).
//!
//! A trajectory's point `k` is meant for `start + k * dt`, where `start` is the instant
//! whose data the prediction was made from. Inference takes time, so by the time a
//! trajectory arrives its first points are already in the past: they are dropped and the
//! point whose time is now is executed. The newest trajectory always wins; until it
//! arrives the previous one keeps running (trajectories overlap), and past its end the last
//! point is held and reported stale.

use crate::joints::JOINT_COUNT;

/// Where the player reads the time; tests inject a fake one.
pub trait Clock {
    fn now_ns(&self) -> i64;
}

/// The process's monotonic clock, in nanoseconds since it was created.
#[derive(Debug)]
pub struct SystemClock(std::time::Instant);

impl Default for SystemClock {
    fn default() -> Self {
        SystemClock(std::time::Instant::now())
    }
}

impl Clock for SystemClock {
    fn now_ns(&self) -> i64 {
        self.0.elapsed().as_nanos() as i64
    }
}

/// A clock that moves only when told to.
#[derive(Debug, Default)]
pub struct FakeClock(std::cell::Cell<i64>);

impl FakeClock {
    pub fn new(at_ns: i64) -> FakeClock {
        FakeClock(std::cell::Cell::new(at_ns))
    }
    pub fn set(&self, ns: i64) {
        self.0.set(ns);
    }
    pub fn advance(&self, ns: i64) {
        self.0.set(self.0.get() + ns);
    }
}

impl Clock for FakeClock {
    fn now_ns(&self) -> i64 {
        self.0.get()
    }
}

/// A predicted future: `points[k]` is for `start_ns + k * dt_ns`.
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    pub start_ns: i64,
    pub dt_ns: i64,
    pub points: Vec<[f32; JOINT_COUNT]>,
}

impl Trajectory {
    /// From a flat `[F * 20]` array.
    pub fn from_flat(start_ns: i64, dt_ns: i64, flat: &[f32]) -> Trajectory {
        let points = flat
            .chunks_exact(JOINT_COUNT)
            .map(|c| {
                let mut p = [0f32; JOINT_COUNT];
                p.copy_from_slice(c);
                p
            })
            .collect();
        Trajectory {
            start_ns,
            dt_ns: dt_ns.max(1),
            points,
        }
    }

    /// The index of the point for time `now_ns` (the last one whose time has come).
    fn index_at(&self, now_ns: i64) -> Option<usize> {
        (now_ns >= self.start_ns).then(|| ((now_ns - self.start_ns) / self.dt_ns) as usize)
    }
}

/// What the player executes at one instant.
#[derive(Debug, Clone, PartialEq)]
pub struct Executed {
    pub command: [f32; JOINT_COUNT],
    /// `start_ns` of the trajectory it came from.
    pub trajectory_start_ns: i64,
    /// The point's index in that trajectory.
    pub index: usize,
    /// The trajectory has run out and its last point is held.
    pub stale: bool,
}

/// Executes the newest trajectory at the point whose time is now.
#[derive(Debug)]
pub struct Player<C: Clock> {
    clock: C,
    current: Option<Trajectory>,
    /// Points dropped because their time had passed when their trajectory arrived.
    pub dropped: usize,
}

impl<C: Clock> Player<C> {
    pub fn new(clock: C) -> Player<C> {
        Player {
            clock,
            current: None,
            dropped: 0,
        }
    }

    pub fn clock(&self) -> &C {
        &self.clock
    }

    /// Hand over a finished prediction. It replaces the current one unless it was made from
    /// older data (a late result of an earlier inference), which is ignored.
    pub fn submit(&mut self, t: Trajectory) -> bool {
        if t.points.is_empty() {
            return false;
        }
        if let Some(c) = &self.current {
            if t.start_ns < c.start_ns {
                return false;
            }
        }
        let now = self.clock.now_ns();
        self.dropped += t.index_at(now).unwrap_or(0).min(t.points.len());
        self.current = Some(t);
        true
    }

    /// The command for now: the current trajectory's point whose time is now, the last point
    /// (stale) past its end, `None` before any trajectory or before its first point's time.
    pub fn step(&self) -> Option<Executed> {
        let t = self.current.as_ref()?;
        let k = t.index_at(self.clock.now_ns())?;
        let stale = k >= t.points.len();
        let index = k.min(t.points.len() - 1);
        Some(Executed {
            command: t.points[index],
            trajectory_start_ns: t.start_ns,
            index,
            stale,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A trajectory whose point k holds the value `tag + k` in every joint.
    fn tagged(start_ns: i64, tag: f32, n: usize) -> Trajectory {
        let flat: Vec<f32> = (0..n).flat_map(|k| [tag + k as f32; JOINT_COUNT]).collect();
        Trajectory::from_flat(start_ns, 20_000_000, &flat)
    }

    #[test]
    fn the_executed_point_is_the_one_whose_time_is_now() {
        let mut p = Player::new(FakeClock::new(0));
        assert_eq!(p.step(), None);
        // Inference started at 1 s and took 47 ms: points 0 and 1 (1.00, 1.02 s) have passed.
        p.clock().set(1_047_000_000);
        p.submit(tagged(1_000_000_000, 0.0, 10));
        assert_eq!(p.dropped, 2);
        let e = p.step().unwrap();
        assert_eq!((e.index, e.command[0], e.stale), (2, 2.0, false));
        // Any instant: the point is floor((now - start) / dt).
        for now in (1_047_000_000..1_199_000_000).step_by(3_700_000) {
            p.clock().set(now);
            let e = p.step().unwrap();
            let want = ((now - 1_000_000_000) / 20_000_000) as usize;
            assert_eq!(e.index, want.min(9));
            assert_eq!(e.command[7], want.min(9) as f32);
        }
        // Past the end the last point is held, flagged stale.
        p.clock().set(1_250_000_000);
        let e = p.step().unwrap();
        assert_eq!((e.index, e.stale), (9, true));
    }

    #[test]
    fn the_newest_trajectory_wins_and_late_old_ones_are_ignored() {
        let mut p = Player::new(FakeClock::new(1_030_000_000));
        p.submit(tagged(1_000_000_000, 0.0, 10));
        // A second inference started at 1.04 s finishes at 1.09 s.
        p.clock().set(1_090_000_000);
        assert_eq!(p.step().unwrap().command[0], 4.0);
        assert!(p.submit(tagged(1_040_000_000, 100.0, 10)));
        let e = p.step().unwrap();
        assert_eq!(
            (e.trajectory_start_ns, e.index, e.command[0]),
            (1_040_000_000, 2, 102.0)
        );
        // A result computed from older data arriving late does not replace it.
        assert!(!p.submit(tagged(1_020_000_000, 200.0, 10)));
        assert_eq!(p.step().unwrap().command[0], 102.0);
    }

    #[test]
    fn nothing_is_executed_before_a_trajectorys_first_point() {
        let mut p = Player::new(FakeClock::new(0));
        p.submit(tagged(500, 0.0, 3));
        assert_eq!(p.step(), None);
        p.clock().advance(500);
        assert_eq!(p.step().unwrap().index, 0);
    }
}
