//! Torso orientation: from the IMU, or reconstructed from tf when the IMU was not recorded.
//! Only roll and pitch are trustworthy, so both sources are reduced to (roll, pitch, yaw 0).

/// Quaternion as (x, y, z, w).
pub type Quat = [f64; 4];

/// Roll (about x) and pitch (about y) of a rotation, in the ZYX (yaw-pitch-roll) convention.
pub fn roll_pitch(q: Quat) -> (f64, f64) {
    let [x, y, z, w] = normalize(q);
    let roll = (2.0 * (w * x + y * z)).atan2(1.0 - 2.0 * (x * x + y * y));
    let pitch = (2.0 * (w * y - z * x)).clamp(-1.0, 1.0).asin();
    (roll, pitch)
}

/// The quaternion of (roll, pitch, yaw = 0).
pub fn from_roll_pitch(roll: f64, pitch: f64) -> Quat {
    let (sr, cr) = (roll / 2.0).sin_cos();
    let (sp, cp) = (pitch / 2.0).sin_cos();
    [sr * cp, cr * sp, -sr * sp, cr * cp]
}

pub fn conjugate(q: Quat) -> Quat {
    [-q[0], -q[1], -q[2], q[3]]
}

pub fn normalize(q: Quat) -> Quat {
    let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    if n > 0.0 && n.is_finite() {
        [q[0] / n, q[1] / n, q[2] / n, q[3] / n]
    } else {
        [0.0, 0.0, 0.0, 1.0]
    }
}

/// The stored orientation for a measured one: yaw dropped, roll and pitch kept.
pub fn yaw_free(q: Quat) -> (Quat, f64, f64) {
    let (roll, pitch) = roll_pitch(q);
    (from_roll_pitch(roll, pitch), roll, pitch)
}

/// The torso orientation from the tf transform `base_link -> base_footprint` (the rotation
/// of the footprint frame seen from the torso): its inverse.
pub fn from_footprint_transform(base_link_to_footprint: Quat) -> (Quat, f64, f64) {
    yaw_free(conjugate(base_link_to_footprint))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn roll_pitch_round_trip() {
        for &(r, p) in &[(0.0, 0.0), (0.3, -0.2), (-1.0, 1.2), (2.5, 0.4)] {
            let (r2, p2) = roll_pitch(from_roll_pitch(r, p));
            assert!(
                (r - r2).abs() < 1e-12 && (p - p2).abs() < 1e-12,
                "{r} {p} -> {r2} {p2}"
            );
        }
    }

    #[test]
    fn yaw_is_removed() {
        // A yawed orientation: yaw 0.7 about z, composed with roll/pitch.
        let (sy, cy) = (0.35f64).sin_cos();
        let yaw = [0.0, 0.0, sy, cy];
        let rp = from_roll_pitch(0.1, 0.2);
        // q = yaw * rp
        let q = [
            yaw[3] * rp[0] + yaw[0] * rp[3] + yaw[1] * rp[2] - yaw[2] * rp[1],
            yaw[3] * rp[1] - yaw[0] * rp[2] + yaw[1] * rp[3] + yaw[2] * rp[0],
            yaw[3] * rp[2] + yaw[0] * rp[1] - yaw[1] * rp[0] + yaw[2] * rp[3],
            yaw[3] * rp[3] - yaw[0] * rp[0] - yaw[1] * rp[1] - yaw[2] * rp[2],
        ];
        let (_, r, p) = yaw_free(q);
        assert!(
            (r - 0.1).abs() < 1e-12 && (p - 0.2).abs() < 1e-12,
            "{r} {p}"
        );
    }
}
