//! How executed commands score against the robot's own: the figures `replay` (over a bag,
//! on a simulated clock) and a live node (on the system's) report alike.

use super::player::Executed;
use crate::joints::JOINT_COUNT;

/// Executed instants scored against the robot's command at the same instant, beside the
/// hold baseline (the command from before each inference started).
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct ExecutionScore {
    /// Instants with an executed command.
    pub executed_ticks: usize,
    /// Their MSE against the robot's commands (rad²).
    pub executed_mse: f64,
    /// The same instants predicted by holding the command from before each inference.
    pub hold_mse: f64,
    /// Instants whose trajectory had run out (its last point held).
    pub stale_ticks: usize,
    /// Trajectory points whose time had passed when their trajectory arrived.
    pub dropped_points: usize,
    /// How many executed instants took each trajectory point (index 0 = the first point):
    /// where the delay compensation lands.
    pub executed_points: Vec<usize>,
    #[serde(skip)]
    sq: f64,
    #[serde(skip)]
    hold_sq: f64,
}

impl ExecutionScore {
    /// For trajectories of `points` points.
    pub fn new(points: usize) -> ExecutionScore {
        ExecutionScore {
            executed_points: vec![0; points],
            ..ExecutionScore::default()
        }
    }

    /// One executed instant: what ran, the robot's command then, the hold baseline's.
    pub fn add(&mut self, e: &Executed, robot: &[f64; JOINT_COUNT], hold: &[f64; JOINT_COUNT]) {
        for j in 0..JOINT_COUNT {
            self.sq += (e.command[j] as f64 - robot[j]).powi(2);
            self.hold_sq += (hold[j] - robot[j]).powi(2);
        }
        self.executed_ticks += 1;
        self.stale_ticks += e.stale as usize;
        if let Some(c) = self.executed_points.get_mut(e.index) {
            *c += 1;
        }
    }

    /// The means, with the player's count of dropped points.
    pub fn finish(mut self, dropped_points: usize) -> ExecutionScore {
        let c = (self.executed_ticks * JOINT_COUNT).max(1) as f64;
        self.executed_mse = self.sq / c;
        self.hold_mse = self.hold_sq / c;
        self.dropped_points = dropped_points;
        self
    }
}
