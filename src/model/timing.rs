//! How fast the inference engine ran: the latency figures `replay` (over a bag) and a live
//! node (on the robot) report alike.

use super::quantile;

/// The engine's predictions and frame encodings, timed.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct EngineTiming {
    /// Predictions made.
    pub inferences: usize,
    /// Denoising steps per prediction (1 for a distilled model).
    pub steps: usize,
    pub latency_ms_p50: f64,
    pub latency_ms_p99: f64,
    /// Wall time to encode one new camera frame (median), if the model sees images.
    pub frame_encode_ms_p50: Option<f64>,
    pub frames_encoded: usize,
}

impl EngineTiming {
    /// From each prediction's latency and each frame encoding's time (ms; reordered).
    pub fn new(
        steps: usize,
        latencies: &mut [f64],
        encodes: &mut [f64],
        frames_encoded: usize,
    ) -> EngineTiming {
        EngineTiming {
            inferences: latencies.len(),
            steps,
            latency_ms_p50: quantile(latencies, 0.5),
            latency_ms_p99: quantile(latencies, 0.99),
            frame_encode_ms_p50: (!encodes.is_empty()).then(|| quantile(encodes, 0.5)),
            frames_encoded,
        }
    }
}
