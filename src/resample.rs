//! Causal resampling onto a fixed grid: every tick holds the last sample at or before it,
//! never anything later. Pure functions over sorted sample times, so causality is testable
//! against a brute-force reference.

/// Tick `k` of a grid: `t_k = t0 + round(k * 1e9 / rate)`, integer ticks that do not drift
/// however long the recording (saturating at the end of time).
pub fn grid_tick(t0: i64, k: u64, rate_hz: f64) -> i64 {
    t0.saturating_add((k as f64 * (1e9 / rate_hz)).round() as i64)
}

/// For each tick, the index of the last sample whose time is `<= tick` (`None` before the
/// first). `times` must be sorted ascending; among equal times the last one wins.
pub fn hold<T: PartialOrd>(times: &[T], ticks: &[T]) -> Vec<Option<usize>> {
    let mut out = Vec::with_capacity(ticks.len());
    let mut next = 0;
    for tick in ticks {
        while next < times.len() && times[next] <= *tick {
            next += 1;
        }
        out.push(next.checked_sub(1));
    }
    out
}

/// What arrival order did to a stream of messages, counted for the import report.
#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Anomalies {
    /// Messages older than the newest seen, but within the reorder window: sorted in.
    pub reordered: u64,
    /// Messages older than the reorder window allows: dropped.
    pub late_dropped: u64,
    /// Backwards clock jumps that split the recording.
    pub clock_jumps: u64,
    /// Samples sharing a timestamp with the previous one of their stream.
    pub duplicate_times: u64,
}

/// How a message fared in [`Timeline::admit`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Admit {
    /// Keep it, in the given segment.
    Keep(usize),
    /// Too late for the reorder window: dropped.
    Late,
}

/// Assigns messages, in file order, to segments of a recording: a bounded reorder window
/// absorbs jitter; a backwards jump beyond `jump_ns` starts a new segment.
#[derive(Debug, Clone)]
pub struct Timeline {
    pub window_ns: i64,
    pub jump_ns: i64,
    /// Newest time seen in the current segment.
    newest: Option<i64>,
    segment: usize,
    pub anomalies: Anomalies,
}

impl Timeline {
    pub fn new(window_ns: i64, jump_ns: i64) -> Self {
        Timeline {
            window_ns,
            jump_ns: jump_ns.max(window_ns),
            newest: None,
            segment: 0,
            anomalies: Anomalies::default(),
        }
    }

    /// Admits one message; `may_split` says whether this stream may signal a clock jump
    /// (synchronized modalities may; a latched game state published long ago may not).
    pub fn admit(&mut self, t: i64, may_split: bool) -> Admit {
        let Some(newest) = self.newest else {
            self.newest = Some(t);
            return Admit::Keep(self.segment);
        };
        if t >= newest {
            self.newest = Some(t);
            return Admit::Keep(self.segment);
        }
        let behind = newest - t;
        if behind <= self.window_ns {
            self.anomalies.reordered += 1;
            Admit::Keep(self.segment)
        } else if may_split && behind > self.jump_ns {
            self.anomalies.clock_jumps += 1;
            self.segment += 1;
            self.newest = Some(t);
            Admit::Keep(self.segment)
        } else {
            self.anomalies.late_dropped += 1;
            Admit::Late
        }
    }

    /// The current segment, and the time every later message of it is at or after (the
    /// newest less the reorder window): earlier samples are final.
    pub fn sealed(&self) -> (usize, i64) {
        let bound = self
            .newest
            .map_or(i64::MIN, |n| n.saturating_sub(self.window_ns));
        (self.segment, bound)
    }

    /// Segments seen so far.
    pub fn segments(&self) -> usize {
        self.segment + 1
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grid_does_not_drift() {
        assert_eq!(grid_tick(1_000, 180_000, 50.0), 1_000 + 3_600_000_000_000);
        let g: Vec<i64> = (0..4).map(|k| grid_tick(0, k, 3.0)).collect();
        assert_eq!(g, vec![0, 333_333_333, 666_666_667, 1_000_000_000]);
    }

    #[test]
    fn hold_takes_the_last_at_or_before() {
        let times = [10, 20, 20, 35];
        assert_eq!(
            hold(&times, &[5, 10, 19, 20, 34, 35, 99]),
            vec![None, Some(0), Some(0), Some(2), Some(2), Some(3), Some(3)]
        );
    }

    #[test]
    fn timeline_reorders_drops_and_splits() {
        let mut tl = Timeline::new(100, 1_000);
        assert_eq!(tl.admit(1_000, true), Admit::Keep(0));
        assert_eq!(tl.admit(950, true), Admit::Keep(0));
        assert_eq!(tl.admit(500, false), Admit::Late);
        assert_eq!(tl.admit(500, true), Admit::Late);
        assert_eq!(tl.admit(-5_000, false), Admit::Late);
        assert_eq!(tl.admit(-5_000, true), Admit::Keep(1));
        assert_eq!(tl.admit(-4_990, true), Admit::Keep(1));
        assert_eq!(tl.segments(), 2);
        assert_eq!(
            tl.anomalies,
            Anomalies {
                reordered: 1,
                late_dropped: 3,
                clock_jumps: 1,
                duplicate_times: 0
            }
        );
    }
}
