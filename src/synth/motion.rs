//! The synthetic robot: smooth, deterministic joint, command and torso signals with
//! alternating walking and standing phases, so tests know the truth at any instant.

use crate::joints::JOINTS;

/// Default seconds of walking, then of standing still, repeated.
pub const WALK_S: f64 = 4.0;
pub const STAND_S: f64 = 3.0;

/// A deterministic robot whose signals are functions of time (seconds since start).
#[derive(Debug, Clone)]
pub struct Motion {
    /// Seconds of each walking phase and each standing phase.
    pub walk_s: f64,
    pub stand_s: f64,
    base: [f64; JOINTS],
    amplitude: [f64; JOINTS],
    phase: [f64; JOINTS],
}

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
            base: [0.0; JOINTS],
            amplitude: [0.0; JOINTS],
            phase: [0.0; JOINTS],
        };
        for j in 0..JOINTS {
            m.base[j] = rng.uniform(-0.6, 0.6);
            m.amplitude[j] = rng.uniform(0.05, 0.4);
            m.phase[j] = rng.uniform(0.0, std::f64::consts::TAU);
        }
        m
    }

    /// Time spent walking up to `t`: frozen while standing, so commands hold still.
    pub fn walked(&self, t: f64) -> f64 {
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
        let tau = self.walked(t);
        self.base[j] + self.amplitude[j] * (std::f64::consts::TAU * 1.6 * tau + self.phase[j]).sin()
    }

    /// The measured angle: the command 20 ms earlier, plus a little deterministic noise.
    pub fn state(&self, j: usize, t: f64) -> f64 {
        let noise = ((t * 1e3).sin() * 43758.5453 + j as f64).fract() * 2e-4 - 1e-4;
        self.command(j, t - 0.02) + noise
    }

    /// Torso roll and pitch against gravity (radians).
    pub fn roll_pitch(&self, t: f64) -> (f64, f64) {
        let tau = self.walked(t);
        let roll = 0.03 * (std::f64::consts::TAU * 1.6 * tau).sin();
        let pitch = 0.05 + 0.02 * (std::f64::consts::TAU * 3.2 * tau).sin();
        (roll, pitch)
    }
}

/// Quaternion (x, y, z, w) of roll about x, then pitch about y (yaw zero).
pub fn quaternion_from_roll_pitch(roll: f64, pitch: f64) -> [f64; 4] {
    let (sr, cr) = (roll / 2.0).sin_cos();
    let (sp, cp) = (pitch / 2.0).sin_cos();
    [sr * cp, cr * sp, -sr * sp, cr * cp]
}

/// A tiny deterministic generator (SplitMix64): reproducible fixtures need no `rand`.
#[derive(Debug, Clone)]
pub struct SplitMix(pub u64);

impl SplitMix {
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [lo, hi).
    pub fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Standard normal (Box-Muller).
    pub fn gaussian(&mut self) -> f64 {
        let u = self.uniform(f64::MIN_POSITIVE, 1.0);
        let v = self.uniform(0.0, 1.0);
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    }

    /// Uniform integer in [0, n).
    pub fn below(&mut self, n: u64) -> u64 {
        if n == 0 {
            0
        } else {
            self.next_u64() % n
        }
    }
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
    fn quaternion_is_unit() {
        let q = quaternion_from_roll_pitch(0.3, -0.2);
        let n: f64 = q.iter().map(|x| x * x).sum();
        assert!((n - 1.0).abs() < 1e-12);
    }
}
