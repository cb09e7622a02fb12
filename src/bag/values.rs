//! Building [`Value`]s of the standard ROS 2 types, for the writers of bags (the generator,
//! export): the inverse of reading them, encoded by [`super::DecodePlan::encode`].

use std::borrow::Cow;

use super::Value;
use crate::joints::CANONICAL_JOINTS;

/// `std_msgs/Header` at `stamp_ns` (nanoseconds since the epoch) in `frame`.
pub fn header(stamp_ns: u64, frame: &str) -> Value<'_> {
    Value::Struct(vec![
        (
            "stamp",
            Value::Struct(vec![
                ("sec", Value::Int((stamp_ns / 1_000_000_000) as i64)),
                ("nanosec", Value::UInt(stamp_ns % 1_000_000_000)),
            ]),
        ),
        ("frame_id", Value::String(Cow::Borrowed(frame))),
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
