//! The synthetic robot: smooth, deterministic joint, command and torso signals with
//! alternating walking and standing phases, so tests know the truth at any instant.

use crate::joints::{HEAD_JOINTS, JOINT_COUNT};
use crate::rng::SplitMix;

/// Default seconds of walking, then of standing still, repeated.
pub const WALK_S: f64 = 4.0;
pub const STAND_S: f64 = 3.0;

/// What the synthetic robot does.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Task {
    /// Walks and stands in alternating phases.
    #[default]
    Walk,
    /// Stands still; every [`CUE_PERIOD_S`] a bright blob appears in the left or the right
    /// half of the camera image (at random) and [`CUE_LEAD_S`] later the arms swing up to
    /// +[`CUE_ARMS_RAD`] (left) or down to -[`CUE_ARMS_RAD`] (right) and back within
    /// [`CUE_MOVE_S`]: which way is in the image alone, so a model can only predict it by
    /// seeing.
    VisualCue,
    /// Stands still for [`GESTURE_STILL_S`], then the arms make a [`GESTURE_S`] gesture up
    /// (to +[`CUE_ARMS_RAD`] and back) or down, drawn at random with the motion's
    /// `up_share` for every cycle and shown nowhere: one history, two futures, each as often
    /// as its probability. No image tells which comes.
    Gestures,
}

/// Seconds of stillness before each gesture, and of the gesture.
pub const GESTURE_STILL_S: f64 = 1.0;
pub const GESTURE_S: f64 = 1.0;

/// Seconds between cues, between the cue and the arms' move, and of the move.
pub const CUE_PERIOD_S: f64 = 0.6;
pub const CUE_LEAD_S: f64 = 0.3;
pub const CUE_MOVE_S: f64 = 0.3;
/// Where the arms go on a cue (radians from their base).
pub const CUE_ARMS_RAD: f64 = 0.5;
/// The arm joints (shoulders and elbows) in canonical order.
pub const ARM_JOINTS: std::ops::Range<usize> = 2..8;

/// How one recording's walking differs from another's on the same robot (the seed shapes
/// the robot: its postures, swings and phases): datasets unlike the shipped fixture, for
/// checking that a result holds on data it was not tuned on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Variation {
    /// The gait's rhythm: joint swings per second of walking.
    pub step_hz: f64,
    /// Every joint's swing scaled by this.
    pub amplitude: f64,
    /// The head's commands sweep this many radians to either side, once every
    /// [`HEAD_DRIFT_PERIOD_S`], walking or standing.
    pub head_drift: f64,
    /// Scale of the measured angles' noise (radians): uniform on (-3, 1) times this, an
    /// offset of one scale and a spread of two either side (the generator's noise since its
    /// first version; a hash of the time, so every run writes the same bag).
    pub sensor_noise: f64,
}

impl Default for Variation {
    fn default() -> Self {
        Variation {
            step_hz: 1.6,
            amplitude: 1.0,
            head_drift: 0.0,
            sensor_noise: 1e-4,
        }
    }
}

/// Seconds of one sweep of the drifting head.
pub const HEAD_DRIFT_PERIOD_S: f64 = 20.0;

/// A deterministic robot whose signals are functions of time (seconds since start).
#[derive(Debug, Clone)]
pub struct Motion {
    /// Seconds of each walking phase and each standing phase.
    pub walk_s: f64,
    pub stand_s: f64,
    pub task: Task,
    /// Under [`Task::Gestures`], the probability of a gesture going up.
    pub up_share: f64,
    /// Draws each cue's side and each gesture's direction (a hash of it and the cycle's
    /// number), apart from the seed that shapes the robot.
    draws: u64,
    pub variation: Variation,
    base: [f64; JOINT_COUNT],
    amplitude: [f64; JOINT_COUNT],
    phase: [f64; JOINT_COUNT],
}

crate::names::named!(
    Task,
    "task",
    "walk" => Task::Walk,
    "visual-cue" => Task::VisualCue,
    "gestures" => Task::Gestures,
);

impl Motion {
    pub fn new(seed: u64) -> Self {
        Self::with_phases(seed, WALK_S, STAND_S)
    }

    /// A robot that walks `walk_s` seconds, then stands `stand_s` seconds, repeatedly.
    pub fn with_phases(seed: u64, walk_s: f64, stand_s: f64) -> Self {
        let mut rng = SplitMix(seed);
        let mut m = Motion {
            walk_s: walk_s.max(0.0),
            stand_s: stand_s.max(0.0),
            task: Task::Walk,
            up_share: 0.5,
            draws: seed,
            variation: Variation::default(),
            base: [0.0; JOINT_COUNT],
            amplitude: [0.0; JOINT_COUNT],
            phase: [0.0; JOINT_COUNT],
        };
        for j in 0..JOINT_COUNT {
            m.base[j] = rng.uniform(-0.6, 0.6);
            m.amplitude[j] = rng.uniform(0.05, 0.4);
            m.phase[j] = rng.uniform(0.0, std::f64::consts::TAU);
        }
        m
    }

    /// The same robot doing `task`.
    pub fn with_task(mut self, task: Task) -> Self {
        self.task = task;
        self
    }

    /// The same robot with its task's random draws seeded by `seed`.
    pub fn with_draws(mut self, seed: u64) -> Self {
        self.draws = seed;
        self
    }

    /// The same robot with gestures going up with probability `p`.
    pub fn with_up_share(mut self, p: f64) -> Self {
        self.up_share = p.clamp(0.0, 1.0);
        self
    }

    /// The same robot walking as `variation` says.
    pub fn with_variation(mut self, variation: Variation) -> Self {
        self.variation = variation;
        self
    }

    /// A uniform draw in [0, 1) for cycle `n` (a hash of the seed and `n`).
    fn draw(&self, n: u64) -> f64 {
        SplitMix(self.draws ^ n.wrapping_mul(0xA076_1D64_78BD_642F)).uniform(0.0, 1.0)
    }

    /// Whether cue `n` (the one shown from `n * CUE_PERIOD_S`) is on the left.
    pub fn cue_left(&self, n: u64) -> bool {
        self.draw(n) < 0.5
    }

    /// Gesture `n` (starting at `n * (GESTURE_STILL_S + GESTURE_S) + GESTURE_STILL_S`):
    /// its start in seconds and whether it goes up.
    pub fn gesture(&self, n: u64) -> (f64, bool) {
        let start = n as f64 * (GESTURE_STILL_S + GESTURE_S) + GESTURE_STILL_S;
        (start, self.draw(n) < self.up_share)
    }

    /// The arms' offset at `t` under [`Task::Gestures`]: half a sine up or down.
    fn gesturing(&self, t: f64) -> f64 {
        let n = (t.max(0.0) / (GESTURE_STILL_S + GESTURE_S)).floor() as u64;
        let (start, up) = self.gesture(n);
        let u = ((t - start) / GESTURE_S).clamp(0.0, 1.0);
        let sign = if up { 1.0 } else { -1.0 };
        sign * CUE_ARMS_RAD * (std::f64::consts::PI * u).sin()
    }

    /// The cue the camera shows at `t`: its number and whether it is on the left.
    pub fn cue_at(&self, t: f64) -> (u64, bool) {
        let n = (t.max(0.0) / CUE_PERIOD_S).floor() as u64;
        (n, self.cue_left(n))
    }

    /// The arms' offset from their base at `t` under [`Task::VisualCue`]: half a sine up
    /// (cue on the left) or down, after the cue's lead.
    fn arms(&self, t: f64) -> f64 {
        let (n, left) = self.cue_at(t);
        let u = ((t - n as f64 * CUE_PERIOD_S - CUE_LEAD_S) / CUE_MOVE_S).clamp(0.0, 1.0);
        let sign = if left { 1.0 } else { -1.0 };
        sign * CUE_ARMS_RAD * (std::f64::consts::PI * u).sin()
    }

    /// Time spent walking up to `t`: frozen while standing, so commands hold still.
    pub fn walked(&self, t: f64) -> f64 {
        if self.task != Task::Walk {
            return 0.0;
        }
        let t = t.max(0.0);
        let cycle = self.walk_s + self.stand_s;
        if cycle <= 0.0 || self.stand_s == 0.0 {
            return t;
        }
        let whole = (t / cycle).floor();
        whole * self.walk_s + (t - whole * cycle).min(self.walk_s)
    }

    /// Whether the robot is standing at `t`.
    pub fn standing(&self, t: f64) -> bool {
        let cycle = self.walk_s + self.stand_s;
        self.stand_s > 0.0 && t.max(0.0) % cycle >= self.walk_s
    }

    /// The commanded angle of joint `j` at `t` (radians).
    pub fn command(&self, j: usize, t: f64) -> f64 {
        let arms = match self.task {
            Task::Walk => None,
            Task::VisualCue => Some(self.arms(t)),
            Task::Gestures => Some(self.gesturing(t)),
        };
        if let Some(arms) = arms {
            return self.base[j] + if ARM_JOINTS.contains(&j) { arms } else { 0.0 };
        }
        let v = &self.variation;
        let tau = self.walked(t);
        let swing = (std::f64::consts::TAU * v.step_hz * tau + self.phase[j]).sin();
        let head = if HEAD_JOINTS.contains(&j) {
            v.head_drift * (std::f64::consts::TAU * t / HEAD_DRIFT_PERIOD_S).sin()
        } else {
            0.0
        };
        self.base[j] + v.amplitude * self.amplitude[j] * swing + head
    }

    /// The measured angle: the command 20 ms earlier, plus a little deterministic noise.
    pub fn state(&self, j: usize, t: f64) -> f64 {
        // `fract` keeps the sign: `unit` lies in (-1, 1).
        let unit = ((t * 1e3).sin() * 43758.5453 + j as f64).fract();
        let scale = self.variation.sensor_noise;
        let noise = unit * (2.0 * scale) - scale;
        self.command(j, t - 0.02) + noise
    }

    /// Torso roll and pitch against gravity (radians).
    pub fn roll_pitch(&self, t: f64) -> (f64, f64) {
        let (tau, hz) = (self.walked(t), self.variation.step_hz);
        let roll = 0.03 * (std::f64::consts::TAU * hz * tau).sin();
        let pitch = 0.05 + 0.02 * (std::f64::consts::TAU * 2.0 * hz * tau).sin();
        (roll, pitch)
    }
}

/// Quaternion (x, y, z, w) of roll about x, then pitch about y (yaw zero).
pub fn quaternion_from_roll_pitch(roll: f64, pitch: f64) -> [f64; 4] {
    let (sr, cr) = (roll / 2.0).sin_cos();
    let (sp, cp) = (pitch / 2.0).sin_cos();
    [sr * cp, cr * sp, -sr * sp, cr * cp]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn commands_hold_while_standing() {
        let m = Motion::new(3);
        let a = m.command(5, WALK_S + 0.1);
        let b = m.command(5, WALK_S + STAND_S - 0.1);
        assert_eq!(a, b);
        assert!(m.standing(WALK_S + 0.5));
        assert!(!m.standing(WALK_S + STAND_S + 0.5));
        assert_ne!(m.command(5, 1.0), m.command(5, 1.1));
    }

    #[test]
    fn a_cue_decides_where_the_arms_go() {
        let m = Motion::new(5).with_task(Task::VisualCue);
        let mut sides = [0usize; 2];
        for n in 1..40u64 {
            let start = n as f64 * CUE_PERIOD_S;
            let left = m.cue_left(n);
            sides[usize::from(left)] += 1;
            assert_eq!(m.cue_at(start + 0.05), (n, left));
            // Still until the lead has passed, at the cue's side halfway through the move.
            let before = m.command(3, start + CUE_LEAD_S - 0.01);
            assert_eq!(before, m.base[3]);
            let peak = m.command(3, start + CUE_LEAD_S + CUE_MOVE_S / 2.0) - m.base[3];
            let goal = if left { CUE_ARMS_RAD } else { -CUE_ARMS_RAD };
            assert!((peak - goal).abs() < 1e-12, "cue {n}: {peak}");
            assert_eq!(m.command(12, start + 0.5), m.command(12, 0.0), "legs still");
        }
        assert!(sides[0] > 5 && sides[1] > 5, "{sides:?}");
    }

    #[test]
    fn gestures_go_up_as_often_as_asked() {
        for p in [0.5, 0.8] {
            let m = Motion::new(9).with_task(Task::Gestures).with_up_share(p);
            let n = 2000;
            let up = (0..n).filter(|&k| m.gesture(k).1).count() as f64 / n as f64;
            assert!((up - p).abs() < 0.04, "{up} for {p}");
            let (start, up) = m.gesture(7);
            let peak = m.command(4, start + GESTURE_S / 2.0) - m.base[4];
            assert!((peak - if up { CUE_ARMS_RAD } else { -CUE_ARMS_RAD }).abs() < 1e-12);
            assert_eq!(m.command(4, start - 0.5), m.base[4], "still before");
            assert_eq!(
                m.command(4, start + GESTURE_S + 0.3),
                m.base[4],
                "and after"
            );
        }
    }

    #[test]
    fn quaternion_is_unit() {
        let q = quaternion_from_roll_pitch(0.3, -0.2);
        let n: f64 = q.iter().map(|x| x * x).sum();
        assert!((n - 1.0).abs() < 1e-12);
    }

    #[test]
    fn a_variation_changes_rhythm_swing_head_and_noise_alone() {
        let plain = Motion::new(4);
        let v = Variation {
            step_hz: 3.2,
            amplitude: 2.0,
            head_drift: 0.3,
            sensor_noise: 0.01,
        };
        let varied = Motion::new(4).with_variation(v);
        let leg = 12;
        for k in 0..40 {
            let t = k as f64 * 0.05; // walking: the first phase
            let swing = |m: &Motion, t: f64| m.command(leg, t) - m.base[leg];
            // Twice the rhythm and twice the swing: at t what the plain robot does at 2t, doubled.
            assert!(
                (swing(&varied, t) - 2.0 * swing(&plain, 2.0 * t)).abs() < 1e-9,
                "t {t}"
            );
        }
        // Standing, the head still sweeps; the legs hold.
        let (a, b) = (WALK_S + 0.5, WALK_S + 2.5);
        assert_eq!(varied.command(leg, a), varied.command(leg, b));
        let want = |t: f64| 0.3 * (std::f64::consts::TAU * t / HEAD_DRIFT_PERIOD_S).sin();
        assert!((varied.command(0, b) - varied.command(0, a) - (want(b) - want(a))).abs() < 1e-12);
        // The measured angle: the command 20 ms before, within (-3, 1) times the noise's
        // scale, and filling that range.
        let errors: Vec<f64> = (0..500)
            .map(|k| {
                let t = 1.0 + k as f64 * 0.013;
                varied.state(leg, t) - varied.command(leg, t - 0.02)
            })
            .collect();
        assert!(errors
            .iter()
            .all(|&e| (-0.03 - 1e-12..=0.01 + 1e-12).contains(&e)));
        assert!(errors.iter().any(|&e| e > 0.009) && errors.iter().any(|&e| e < -0.027));
        assert_eq!(Motion::new(4).variation, Variation::default());
    }
}
