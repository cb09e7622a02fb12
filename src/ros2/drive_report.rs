//! What `drive` tells while it runs (a status line each second) and when it stops.

use std::collections::BTreeMap;

use crate::model::{EngineTiming, ExecutionScore};

/// What the node tells its caller while it runs.
#[derive(Debug, Clone, PartialEq)]
pub enum DriveEvent {
    /// Still missing (publishers of a topic, or a first sample of a modality).
    Waiting(Vec<String>),
    /// Every modality has a sample: ticks start.
    Started { topics: BTreeMap<String, String> },
    /// The last status period.
    Status(Status),
}

/// One status period (a second).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Status {
    pub rate_hz: f64,
    pub latency_ms_p50: f64,
    pub latency_ms_p99: f64,
    pub dropped_points: usize,
    pub stale_ticks: usize,
    pub stale_input_ticks: usize,
    /// Commands the writer failed to send (retried).
    pub write_errors: usize,
}

impl std::fmt::Display for Status {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{:.1} Hz, latency p50 {:.1} ms p99 {:.1} ms, {} points dropped, {} stale ticks, {} ticks on stale input",
            self.rate_hz,
            self.latency_ms_p50,
            self.latency_ms_p99,
            self.dropped_points,
            self.stale_ticks,
            self.stale_input_ticks
        )?;
        if self.write_errors > 0 {
            write!(f, ", {} commands failed to send", self.write_errors)?;
        }
        Ok(())
    }
}

#[derive(Debug, Clone, serde::Serialize)]
pub struct DriveReport {
    /// The topic used for each role.
    pub topics: BTreeMap<String, String>,
    pub command_topic: String,
    pub command_type: String,
    /// Seconds from joining the domain to the first tick.
    pub waited_s: f64,
    pub ticks: usize,
    pub published: usize,
    #[serde(flatten)]
    pub timing: EngineTiming,
    /// The executed commands against the robot's command held at the same instant, as
    /// `replay` scores them against the recording (point 0 is for the tick after the
    /// newest one the prediction saw). Empty when the node's own commands are the command
    /// history (it alone commands the robot, or publishes where the history is read).
    #[serde(flatten)]
    pub score: ExecutionScore,
    /// Published instants with a joint state older than the stale limit: the last command
    /// held (not scored).
    pub stale_input_ticks: usize,
    /// Ticks the loop came to late by more than a tick (skipped, not bunched).
    pub late_ticks: usize,
    /// From a prediction being asked for to its start (ms): what a busy engine added to
    /// its latency (a frame's encoding runs beside it, not before it).
    pub wait_ms_p50: f64,
    pub wait_ms_p99: f64,
    /// Ticks and camera frames dropped as stale: newer ones came before a busy engine (or
    /// frame encoder) took them.
    pub dropped_ticks: usize,
    pub dropped_frames: usize,
    /// Commands the DDS writer failed to send (each retried at the next turn of the loop).
    pub write_errors: usize,
    /// Messages that did not decode (each named in a warning).
    pub bad_messages: usize,
}

impl std::fmt::Display for DriveReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} commands on {} ({}) over {} ticks, {} predictions ({} steps each): latency p50 {:.2} ms, p99 {:.2} ms (waited p99 {:.2} ms); {}, {} stale ticks, {} on stale input, {} points dropped",
            self.published,
            self.command_topic,
            self.command_type,
            self.ticks,
            self.timing.inferences,
            self.timing.steps,
            self.timing.latency_ms_p50,
            self.timing.latency_ms_p99,
            self.wait_ms_p99,
            match self.score.executed_ticks {
                0 => "executed commands not scored (its own commands are the history)".to_string(),
                _ => format!(
                    "executed MSE {:.5} rad^2 (hold {:.5})",
                    self.score.executed_mse, self.score.hold_mse
                ),
            },
            self.score.stale_ticks,
            self.stale_input_ticks,
            self.score.dropped_points
        )?;
        if self.dropped_ticks + self.dropped_frames > 0 {
            write!(
                f,
                ", {} ticks and {} frames dropped as stale",
                self.dropped_ticks, self.dropped_frames
            )?;
        }
        if self.write_errors > 0 {
            write!(
                f,
                ", {} commands failed to send (retried)",
                self.write_errors
            )?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn report(score: ExecutionScore) -> DriveReport {
        DriveReport {
            topics: BTreeMap::new(),
            command_topic: "/DynamixelController/command".into(),
            command_type: "bitbots_msgs/msg/JointCommand".into(),
            waited_s: 0.5,
            ticks: 500,
            published: 500,
            timing: EngineTiming::default(),
            score,
            stale_input_ticks: 0,
            late_ticks: 0,
            wait_ms_p50: 0.0,
            wait_ms_p99: 0.0,
            dropped_ticks: 0,
            dropped_frames: 0,
            write_errors: 0,
            bad_messages: 0,
        }
    }

    /// Alone on the robot, the node's own commands are the history: nothing independent to
    /// score against, and the report says so rather than printing an MSE of zero.
    #[test]
    fn a_run_with_nothing_to_score_says_so() {
        let text = report(ExecutionScore::default()).to_string();
        assert!(
            text.contains("executed commands not scored (its own commands are the history)"),
            "{text}"
        );
        assert!(!text.contains("MSE"), "{text}");
        let mut scored = ExecutionScore::default();
        (scored.executed_ticks, scored.executed_mse, scored.hold_mse) = (10, 0.00123, 0.00456);
        let text = report(scored).to_string();
        assert!(
            text.contains("executed MSE 0.00123 rad^2 (hold 0.00456)"),
            "{text}"
        );
    }
}
