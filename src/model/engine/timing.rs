//! How fast the inference engine ran: the latency figures `replay` (over a bag) and a live
//! node (on the robot) report alike.

use crate::model::quantile;
use crate::rng::SplitMix;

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
    /// From the bounded samples of a long run (a live node's) and how many were seen.
    pub fn sampled(
        steps: usize,
        latencies: &mut Sample,
        encodes: &mut Sample,
        frames_encoded: usize,
    ) -> EngineTiming {
        EngineTiming {
            inferences: latencies.seen(),
            ..EngineTiming::new(
                steps,
                &mut latencies.kept,
                &mut encodes.kept,
                frames_encoded,
            )
        }
    }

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

/// A bounded sample of a run's timings, so a node that runs for hours reports its quantiles
/// from a fixed amount of memory: every value while fewer than [`Sample::CAP`] have come,
/// then each new one takes a random kept one's place with chance `CAP / seen` (reservoir
/// sampling, Vitter's algorithm R), so that every value seen is kept with the same chance.
#[derive(Debug, Clone)]
pub struct Sample {
    kept: Vec<f64>,
    seen: usize,
    rng: SplitMix,
}

impl Default for Sample {
    fn default() -> Self {
        Sample {
            kept: Vec::new(),
            seen: 0,
            rng: SplitMix(0x5eed),
        }
    }
}

impl Sample {
    /// Values kept at most: quantiles within about half a percentile of the whole run's.
    pub const CAP: usize = 1 << 16;

    pub fn push(&mut self, v: f64) {
        self.seen += 1;
        if self.kept.len() < Self::CAP {
            self.kept.push(v);
        } else {
            let k = self.rng.below(self.seen as u64) as usize;
            if k < Self::CAP {
                self.kept[k] = v;
            }
        }
    }

    /// Values pushed, kept or not.
    pub fn seen(&self) -> usize {
        self.seen
    }

    pub fn kept(&self) -> usize {
        self.kept.len()
    }

    /// The `q` quantile of the kept values (0 when there are none).
    pub fn quantile(&mut self, q: f64) -> f64 {
        quantile(&mut self.kept, q)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A day at 50 Hz in bounded memory, its quantiles those of every value.
    #[test]
    fn a_long_run_keeps_a_bounded_sample_with_the_runs_quantiles() {
        let mut s = Sample::default();
        let mut all = Vec::new();
        let mut rng = SplitMix(7);
        // Latencies that drift over the run: a sample of only the first or the last values
        // would get the quantiles wrong.
        let n = 1_000_000;
        for i in 0..n {
            let v = 5.0 + 10.0 * i as f64 / n as f64 + rng.uniform(0.0, 2.0);
            s.push(v);
            all.push(v);
        }
        assert_eq!(s.seen(), n);
        assert_eq!(s.kept(), Sample::CAP);
        let t = EngineTiming::sampled(1, &mut s, &mut Sample::default(), 0);
        let (p50, p99) = (quantile(&mut all, 0.5), quantile(&mut all, 0.99));
        assert_eq!(t.inferences, n);
        assert!(
            (t.latency_ms_p50 - p50).abs() < 0.05,
            "{} vs {p50}",
            t.latency_ms_p50
        );
        assert!(
            (t.latency_ms_p99 - p99).abs() < 0.05,
            "{} vs {p99}",
            t.latency_ms_p99
        );
        assert_eq!(t.frame_encode_ms_p50, None);
    }
}
