//! `soccerdata filter`: the standing-still mask of every recording, computed with a rule,
//! counted, and stored in the dataset for the window server.

use std::fmt;
use std::path::Path;

use serde::Serialize;

use crate::recording::TICK_HZ;
use crate::still::{still_mask, StillRule};
use crate::store::still_mask;
use crate::store::Dataset;
use crate::store::StoreError;

/// The still windows of one recording.
#[derive(Debug, Clone, Serialize)]
pub struct RecordingStill {
    pub recording: String,
    pub windows: usize,
    pub still_windows: usize,
    pub still_minutes: f64,
    pub still_share: f64,
}

/// What `filter` found and stored.
#[derive(Debug, Clone, Serialize)]
pub struct FilterReport {
    pub rule: StillRule,
    pub recordings: Vec<RecordingStill>,
    pub windows: usize,
    pub still_windows: usize,
    pub still_minutes: f64,
    pub still_share: f64,
}

fn minutes(ticks: usize) -> f64 {
    ticks as f64 / TICK_HZ / 60.0
}

fn share(part: usize, whole: usize) -> f64 {
    if whole > 0 {
        part as f64 / whole as f64
    } else {
        0.0
    }
}

/// The rule's `min_still` from seconds (the CLI's unit) to ticks.
pub fn min_still_ticks(seconds: f64) -> usize {
    (seconds * TICK_HZ).round() as usize
}

/// Computes the mask of every recording of the dataset at `path` and stores it there.
pub fn filter(path: &Path, rule: &StillRule) -> Result<FilterReport, StoreError> {
    let ds = Dataset::open(path)?;
    let mut recordings = Vec::new();
    let mut masks = Vec::new();
    let mut names = Vec::new();
    for r in ds.recordings() {
        let mask = still_mask(&r.ticks.joint_command, rule);
        let windows = (r.ticks.len() + 1).saturating_sub(rule.target);
        let still = mask.iter().filter(|s| **s).count();
        recordings.push(RecordingStill {
            recording: r.meta.name.clone(),
            windows,
            still_windows: still,
            still_minutes: minutes(still),
            still_share: share(still, windows),
        });
        names.push(r.meta.name.clone());
        masks.push(mask);
    }
    // The dataset is closed before the mask is written into it.
    drop(ds);
    still_mask::save(path, &names, &masks, rule)?;
    let windows = recordings.iter().map(|r| r.windows).sum();
    let still = recordings.iter().map(|r| r.still_windows).sum();
    Ok(FilterReport {
        rule: *rule,
        recordings,
        windows,
        still_windows: still,
        still_minutes: minutes(still),
        still_share: share(still, windows),
    })
}

impl fmt::Display for FilterReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for r in &self.recordings {
            writeln!(
                f,
                "{}: {} of {} windows still ({:.2} min, {:.1}%)",
                r.recording,
                r.still_windows,
                r.windows,
                r.still_minutes,
                100.0 * r.still_share
            )?;
        }
        write!(
            f,
            "overall: {} of {} windows still ({:.2} min, {:.1}%)",
            self.still_windows,
            self.windows,
            self.still_minutes,
            100.0 * self.still_share
        )
    }
}
