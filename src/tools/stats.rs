//! Dataset statistics: the SoccerDiffusion paper's Table 1 (durations and samples per
//! modality), for the whole dataset, per team and per event, plus per-recording rows.

use std::collections::BTreeMap;

use serde::Serialize;

use crate::recording::{GameState, Recording};
use crate::still::{still_mask, StillRule};
use crate::store::Dataset;

/// Minutes: minimum, mean, standard deviation (sample), maximum, total.
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct Durations {
    pub min: f64,
    pub mean: f64,
    pub sd: f64,
    pub max: f64,
    pub total: f64,
}

/// Samples per modality: unique frames for images, 50 Hz ticks for the rest.
#[derive(Debug, Clone, Default, Serialize, PartialEq, Eq)]
pub struct Samples {
    pub image: u64,
    pub rotation: u64,
    pub joint_state: u64,
    pub joint_command: u64,
    pub game_state: u64,
    pub total: u64,
}

/// One Table 1 block.
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct Table {
    pub recordings: usize,
    pub duration_minutes: Durations,
    pub samples: Samples,
}

#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct RecordingRow {
    pub name: String,
    pub team: String,
    pub event: String,
    pub minutes: f64,
    pub samples: Samples,
    /// Ticks per game state.
    pub game_state_ticks: BTreeMap<String, u64>,
    /// Share of windows that are standing still (default rule).
    pub still_share: f64,
    pub frames: FrameCoverage,
}

/// How well the kept camera frames cover a recording.
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct FrameCoverage {
    /// Kept frames per second of recording.
    pub per_second: f64,
    /// Share of ticks whose newest frame (at or before the tick) is at most
    /// `FRESH_NS` old: where a window sees a current picture.
    pub fresh_share: f64,
    /// The longest time between two kept frames, or from the first tick to the first
    /// frame and from the last frame to the last tick (seconds).
    pub longest_gap_s: f64,
}

/// A frame is fresh for 1.5 image periods (150 ms at 10 Hz): a camera at the image rate
/// keeps every tick fresh despite its jitter; one missing frame shows.
pub const FRESH_NS: i64 = (1.5e9 / crate::recording::IMAGE_HZ) as i64;

/// Per tick: whether its newest camera frame is at most [`FRESH_NS`] old.
pub(super) fn fresh_ticks(r: &Recording) -> Vec<bool> {
    r.ticks
        .time_ns
        .iter()
        .map(|&t| {
            let n = r.frames_until(t);
            n > 0 && t - r.frame_times_ns[n - 1] <= FRESH_NS
        })
        .collect()
}

fn frame_coverage(r: &Recording) -> FrameCoverage {
    let (Some(&first), Some(&last)) = (r.ticks.time_ns.first(), r.ticks.time_ns.last()) else {
        return FrameCoverage::default();
    };
    let fresh = fresh_ticks(r).iter().filter(|f| **f).count();
    let mut edges = vec![first];
    edges.extend(
        r.frame_times_ns
            .iter()
            .filter(|&&t| t >= first && t <= last),
    );
    edges.push(last);
    let longest = edges.windows(2).map(|w| w[1] - w[0]).max().unwrap_or(0);
    let seconds = (last - first) as f64 / 1e9;
    FrameCoverage {
        per_second: if seconds > 0.0 {
            r.frame_times_ns.len() as f64 / seconds
        } else {
            0.0
        },
        fresh_share: fresh as f64 / r.ticks.len() as f64,
        longest_gap_s: longest as f64 / 1e9,
    }
}

#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Stats {
    pub dataset: Table,
    pub by_team: BTreeMap<String, Table>,
    pub by_event: BTreeMap<String, Table>,
    pub recordings: Vec<RecordingRow>,
}

fn minutes(r: &Recording) -> f64 {
    r.ticks.len() as f64 / crate::recording::TICK_HZ / 60.0
}

fn samples(r: &Recording) -> Samples {
    let n = r.ticks.len() as u64;
    let image = r.frame_times_ns.len() as u64;
    Samples {
        image,
        rotation: n,
        joint_state: n,
        joint_command: n,
        game_state: n,
        total: image + 4 * n,
    }
}

fn table<'a>(recs: impl Iterator<Item = &'a Recording>) -> Table {
    let recs: Vec<&Recording> = recs.collect();
    let mins: Vec<f64> = recs.iter().map(|r| minutes(r)).collect();
    let n = mins.len();
    // Not `sum()`: an empty f64 sum is -0.0, which prints as "-0.00".
    let total = mins.iter().fold(0.0, |a, m| a + m);
    let mean = if n > 0 { total / n as f64 } else { 0.0 };
    let sd = if n > 1 {
        (mins.iter().map(|m| (m - mean).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt()
    } else {
        0.0
    };
    let mut s = Samples::default();
    for r in &recs {
        let x = samples(r);
        s.image += x.image;
        s.rotation += x.rotation;
        s.joint_state += x.joint_state;
        s.joint_command += x.joint_command;
        s.game_state += x.game_state;
        s.total += x.total;
    }
    Table {
        recordings: n,
        duration_minutes: Durations {
            min: mins
                .iter()
                .copied()
                .fold(f64::INFINITY, f64::min)
                .min(if n == 0 { 0.0 } else { f64::INFINITY }),
            mean,
            sd,
            max: mins.iter().copied().fold(0.0, f64::max),
            total,
        },
        samples: s,
    }
}

/// The event of a recording: its location, or `unknown`.
pub fn event(r: &Recording) -> String {
    r.meta
        .location
        .clone()
        .filter(|l| !l.is_empty())
        .unwrap_or_else(|| "unknown".into())
}

pub fn stats(ds: &Dataset) -> Stats {
    let recs = ds.recordings();
    let mut by_team: BTreeMap<String, Vec<&Recording>> = BTreeMap::new();
    let mut by_event: BTreeMap<String, Vec<&Recording>> = BTreeMap::new();
    for r in recs {
        by_team.entry(r.meta.team.clone()).or_default().push(r);
        by_event.entry(event(r)).or_default().push(r);
    }
    let rule = StillRule::default();
    Stats {
        dataset: table(recs.iter()),
        by_team: by_team
            .into_iter()
            .map(|(k, v)| (k, table(v.into_iter())))
            .collect(),
        by_event: by_event
            .into_iter()
            .map(|(k, v)| (k, table(v.into_iter())))
            .collect(),
        recordings: recs
            .iter()
            .map(|r| {
                let mut game_state_ticks = BTreeMap::new();
                for g in [
                    GameState::Playing,
                    GameState::Positioning,
                    GameState::Stopped,
                    GameState::Unknown,
                ] {
                    game_state_ticks.insert(
                        g.as_str().to_string(),
                        r.ticks.game_state.iter().filter(|x| **x == g).count() as u64,
                    );
                }
                let mask = still_mask(&r.ticks.joint_command, &rule);
                let windows = (r.ticks.len() + 1).saturating_sub(rule.target);
                RecordingRow {
                    name: r.meta.name.clone(),
                    team: r.meta.team.clone(),
                    event: event(r),
                    minutes: minutes(r),
                    samples: samples(r),
                    game_state_ticks,
                    still_share: if windows > 0 {
                        mask.iter().filter(|s| **s).count() as f64 / windows as f64
                    } else {
                        0.0
                    },
                    frames: frame_coverage(r),
                }
            })
            .collect(),
    }
}

impl Table {
    /// The paper's Table 1 rows as text.
    pub fn text(&self, title: &str) -> String {
        let d = &self.duration_minutes;
        let s = &self.samples;
        format!(
            "{title}: {} recordings\n  duration [min]   min {:.2}  mean {:.2} ± {:.2}  max {:.2}  total {:.2}\n  samples          image {}  rotation {}  joint state {}  joint command {}  game state {}  total {}\n",
            self.recordings, d.min, d.mean, d.sd, d.max, d.total, s.image, s.rotation, s.joint_state, s.joint_command, s.game_state, s.total
        )
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn an_empty_dataset_has_no_negative_zeros() {
        let text = super::table(std::iter::empty()).text("dataset");
        assert!(text.contains("total 0.00"), "{text}");
        assert!(!text.contains("-0.00"), "{text}");
    }
}
