//! Building [`Value`]s of the standard ROS 2 types, for the writers of bags (the generator,
//! export): the inverse of reading them, encoded by [`super::DecodePlan::encode`].

use std::borrow::Cow;

use super::Value;
use crate::joints::CANONICAL_JOINTS;

/// `builtin_interfaces/Time` at `t_ns` (nanoseconds since the epoch).
pub fn time(t_ns: u64) -> Value<'static> {
    Value::Struct(vec![
        ("sec", Value::Int((t_ns / 1_000_000_000) as i64)),
        ("nanosec", Value::UInt(t_ns % 1_000_000_000)),
    ])
}

/// `std_msgs/Header` at `stamp_ns` (nanoseconds since the epoch) in `frame`.
pub fn header(stamp_ns: u64, frame: &str) -> Value<'_> {
    Value::Struct(vec![
        ("stamp", time(stamp_ns)),
        ("frame_id", Value::String(Cow::Borrowed(frame))),
    ])
}

/// A joint command under every layout a robot takes one in: Bit-Bots' `JointCommand`
/// (each of its versions: names, positions, -1 for "the motor's default" in the rest) and
/// `sensor_msgs/JointState` (`name`, `position`). The encoder takes the fields its schema has.
pub fn joint_command<'a>(stamp_ns: u64, names: Value<'a>, positions: &[f64]) -> Value<'a> {
    let minus_one = || floats(positions.iter().map(|_| -1.0));
    Value::Struct(vec![
        ("header", header(stamp_ns, "")),
        ("from_hcm", Value::Bool(false)),
        ("joint_names", names.clone()),
        ("positions", floats(positions.iter().copied())),
        ("velocities", minus_one()),
        ("accelerations", minus_one()),
        ("max_currents", minus_one()),
        ("max_torques", minus_one()),
        ("kp", minus_one()),
        ("kd", minus_one()),
        ("name", names),
        ("position", floats(positions.iter().copied())),
    ])
}

/// A `float64[]`.
pub fn floats(v: impl IntoIterator<Item = f64>) -> Value<'static> {
    Value::Array(v.into_iter().map(Value::Float).collect())
}

/// A `string[]` of canonical joint names, by canonical index.
pub fn joint_names(idx: impl IntoIterator<Item = usize>) -> Value<'static> {
    Value::Array(
        idx.into_iter()
            .map(|j| Value::String(Cow::Borrowed(CANONICAL_JOINTS[j])))
            .collect(),
    )
}

/// `geometry_msgs/Quaternion` from (x, y, z, w).
pub fn quaternion(q: [f64; 4]) -> Value<'static> {
    Value::Struct(vec![
        ("x", Value::Float(q[0])),
        ("y", Value::Float(q[1])),
        ("z", Value::Float(q[2])),
        ("w", Value::Float(q[3])),
    ])
}
