//! The canonical joint set (Wolfgang-OP, 20 joints) every dataset is stored in.

/// Canonical joint names, in storage order.
pub const CANONICAL_JOINTS: [&str; 20] = [
    "HeadPan",
    "HeadTilt",
    "LShoulderPitch",
    "LShoulderRoll",
    "LElbow",
    "RShoulderPitch",
    "RShoulderRoll",
    "RElbow",
    "LHipYaw",
    "LHipRoll",
    "LHipPitch",
    "LKnee",
    "LAnklePitch",
    "LAnkleRoll",
    "RHipYaw",
    "RHipRoll",
    "RHipPitch",
    "RKnee",
    "RAnklePitch",
    "RAnkleRoll",
];

/// Number of canonical joints.
pub const JOINT_COUNT: usize = CANONICAL_JOINTS.len();

/// The head joints, which Bit-Bots command on their own (partial command sets).
pub const HEAD_JOINTS: [usize; 2] = [0, 1];
