//! Standing-still detection (DESIGN §7): a window is still when every joint command moves
//! less than a threshold (peak to peak) over its history and target. Computed once per
//! recording with sliding minima and maxima, and stored beside the recording.

use std::collections::VecDeque;

use crate::joints::JOINT_COUNT;

/// How stillness is judged.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct StillRule {
    /// Peak-to-peak radians every joint command must stay under.
    pub threshold: f64,
    /// History and target lengths of the windows judged (ticks).
    pub history: usize,
    pub target: usize,
    /// Still runs shorter than this many windows are not flagged.
    pub min_still: usize,
}

impl Default for StillRule {
    fn default() -> Self {
        StillRule {
            threshold: 0.01,
            history: 100,
            target: 10,
            min_still: 0,
        }
    }
}

/// Per tick `i`: whether the window with "now" at `i` (ticks `[i - history, i + target)`,
/// clipped to the recording) is still. Ticks without a full target are never still.
pub fn still_mask(commands: &[[f64; JOINT_COUNT]], rule: &StillRule) -> Vec<bool> {
    let n = commands.len();
    if n < rule.target.max(1) {
        return vec![false; n];
    }
    let windows = n - rule.target + 1;
    let mut still = vec![true; n];
    still[windows..].fill(false);
    for j in 0..JOINT_COUNT {
        let col: Vec<f64> = commands.iter().map(|row| row[j]).collect();
        clear_moving(&col, rule, &mut still[..windows]);
    }
    if rule.min_still > 1 {
        let mut i = 0;
        while i < n {
            if still[i] {
                let start = i;
                while i < n && still[i] {
                    i += 1;
                }
                if i - start < rule.min_still {
                    still[start..i].iter_mut().for_each(|s| *s = false);
                }
            } else {
                i += 1;
            }
        }
    }
    still
}

/// Clears `still[i]` where `col` moves by `rule.threshold` or more over window `i`, using
/// monotone queues: window `i` covers `[i - history, i + target)`, and both ends advance
/// by one tick a window.
fn clear_moving(col: &[f64], rule: &StillRule, still: &mut [bool]) {
    let mut maxq: VecDeque<usize> = VecDeque::new();
    let mut minq: VecDeque<usize> = VecDeque::new();
    let mut next = 0;
    for (i, s) in still.iter_mut().enumerate() {
        let hi = i + rule.target;
        let lo = i.saturating_sub(rule.history);
        while next < hi {
            let v = col[next];
            while maxq.back().is_some_and(|&b| col[b] <= v) {
                maxq.pop_back();
            }
            while minq.back().is_some_and(|&b| col[b] >= v) {
                minq.pop_back();
            }
            maxq.push_back(next);
            minq.push_back(next);
            next += 1;
        }
        while maxq.front().is_some_and(|&f| f < lo) {
            maxq.pop_front();
        }
        while minq.front().is_some_and(|&f| f < lo) {
            minq.pop_front();
        }
        if let (Some(&a), Some(&b)) = (maxq.front(), minq.front()) {
            if col[a] - col[b] >= rule.threshold {
                *s = false;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_brute_force() {
        let mut rng = crate::rng::SplitMix(5);
        let mut cmds = vec![[0.0; JOINT_COUNT]; 400];
        for (k, row) in cmds.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                // Still between ticks 150 and 300, small noise elsewhere on some joints.
                *v = if (150..300).contains(&k) {
                    0.3
                } else {
                    0.3 + rng.uniform(-0.02, 0.02) * (j % 3) as f64
                };
            }
        }
        let rule = StillRule {
            history: 20,
            target: 5,
            ..StillRule::default()
        };
        let mask = still_mask(&cmds, &rule);
        for i in 0..cmds.len() {
            let want = i + rule.target <= cmds.len()
                && (0..JOINT_COUNT).all(|j| {
                    let span = &cmds[i.saturating_sub(rule.history)..i + rule.target];
                    let hi = span.iter().map(|r| r[j]).fold(f64::MIN, f64::max);
                    let lo = span.iter().map(|r| r[j]).fold(f64::MAX, f64::min);
                    hi - lo < rule.threshold
                });
            assert_eq!(mask[i], want, "tick {i}");
        }
        assert!(mask[200]);
        let short = still_mask(
            &cmds,
            &StillRule {
                min_still: 500,
                ..rule
            },
        );
        assert!(short.iter().all(|s| !s));
    }
}
