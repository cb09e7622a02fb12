//! The statistics LeRobot normalises with (`meta/stats.json`, and each episode's `stats/...`
//! columns), computed as LeRobot 0.4's `compute_episode_stats` and `aggregate_stats` do:
//! per dimension min, max, mean, standard deviation (of the population), count, and the
//! quantiles 1, 10, 50, 90 and 99 % read off a 5000-bin histogram between min and max.
//!
//! One difference, on purpose: LeRobot squares image pixels as `uint8` (so the squares wrap
//! and its image std is wrong); here they are squared as numbers. Image statistics are of
//! the frames LeRobot would sample (`sample_indices`, every third pixel of a 480 px frame)
//! and scaled to [0, 1].

use serde_json::{json, Value};

/// LeRobot's quantiles and their keys.
const QUANTILES: [(f64, &str); 5] = [
    (0.01, "q01"),
    (0.10, "q10"),
    (0.50, "q50"),
    (0.90, "q90"),
    (0.99, "q99"),
];
const BINS: usize = 5000;

/// One feature's statistics, a value per dimension.
#[derive(Debug, Clone, PartialEq)]
pub struct FeatureStats {
    pub min: Vec<f64>,
    pub max: Vec<f64>,
    pub mean: Vec<f64>,
    pub std: Vec<f64>,
    /// Rows (or, for images, sampled frames) counted.
    pub count: u64,
    /// Per quantile of [`QUANTILES`], a value per dimension.
    pub quantiles: [Vec<f64>; 5],
}

impl FeatureStats {
    /// The statistics of `values`, `dims` to a row, counting `count` rows.
    pub fn of(values: &[f64], dims: usize, count: u64) -> FeatureStats {
        let rows = values.len() / dims.max(1);
        let columns: Vec<Column> = (0..dims)
            .map(|d| {
                let mut column: Vec<(f64, u64)> =
                    (0..rows).map(|r| (values[r * dims + d], 1)).collect();
                column_stats(&mut column)
            })
            .collect();
        FeatureStats::from_columns(&columns, count)
    }

    /// The statistics of 8-bit image channels given as value counts (`counts[c][v]`: how
    /// often channel `c` took value `v` over the sampled frames), scaled to [0, 1] as
    /// LeRobot scales them; `frames` is the count.
    pub fn of_pixels(counts: &[[u64; 256]], frames: u64) -> FeatureStats {
        let columns: Vec<Column> = counts
            .iter()
            .map(|c| {
                let mut column: Vec<(f64, u64)> = (0..256)
                    .filter(|v| c[*v] > 0)
                    .map(|v| (v as f64, c[v]))
                    .collect();
                let s = column_stats(&mut column);
                Column {
                    min: s.min / 255.0,
                    max: s.max / 255.0,
                    mean: s.mean / 255.0,
                    std: s.std / 255.0,
                    quantiles: s.quantiles.map(|q| q / 255.0),
                }
            })
            .collect();
        FeatureStats::from_columns(&columns, frames)
    }

    fn from_columns(columns: &[Column], count: u64) -> FeatureStats {
        let pick = |f: fn(&Column) -> f64| columns.iter().map(f).collect::<Vec<f64>>();
        let mut quantiles: [Vec<f64>; 5] = Default::default();
        for (k, q) in quantiles.iter_mut().enumerate() {
            *q = columns.iter().map(|c| c.quantiles[k]).collect();
        }
        FeatureStats {
            min: pick(|c| c.min),
            max: pick(|c| c.max),
            mean: pick(|c| c.mean),
            std: pick(|c| c.std),
            count,
            quantiles,
        }
    }

    /// Statistics of several episodes together, as `aggregate_feature_stats`: min of mins,
    /// max of maxes, count-weighted means and quantiles, and the pooled variance.
    pub fn aggregate(parts: &[FeatureStats]) -> Option<FeatureStats> {
        let first = parts.first()?;
        let dims = first.mean.len();
        let total: u64 = parts.iter().map(|p| p.count).sum();
        let n = total.max(1) as f64;
        let weighted = |f: &dyn Fn(&FeatureStats, usize) -> f64| -> Vec<f64> {
            (0..dims)
                .map(|d| parts.iter().map(|p| f(p, d) * p.count as f64).sum::<f64>() / n)
                .collect()
        };
        let mean = weighted(&|p, d| p.mean[d]);
        let variance = weighted(&|p, d| p.std[d].powi(2) + (p.mean[d] - mean[d]).powi(2));
        let mut quantiles: [Vec<f64>; 5] = Default::default();
        for (k, q) in quantiles.iter_mut().enumerate() {
            *q = weighted(&|p, d| p.quantiles[k][d]);
        }
        let fold = |f: fn(f64, f64) -> f64, get: fn(&FeatureStats) -> &Vec<f64>| -> Vec<f64> {
            (0..dims)
                .map(|d| parts.iter().map(|p| get(p)[d]).reduce(f).unwrap_or(0.0))
                .collect()
        };
        Some(FeatureStats {
            min: fold(f64::min, |p| &p.min),
            max: fold(f64::max, |p| &p.max),
            mean,
            std: variance.iter().map(|v| v.sqrt()).collect(),
            count: total,
            quantiles,
        })
    }

    /// The JSON LeRobot writes: each statistic a list per dimension, images as
    /// `[[[r]], [[g]], [[b]]]` (shape 3 x 1 x 1), the count as `[n]`.
    pub fn to_json(&self, image: bool) -> Value {
        let shape = |v: &[f64]| -> Value {
            if image {
                Value::Array(v.iter().map(|x| json!([[x]])).collect())
            } else {
                json!(v)
            }
        };
        let mut m = serde_json::Map::new();
        m.insert("min".into(), shape(&self.min));
        m.insert("max".into(), shape(&self.max));
        m.insert("mean".into(), shape(&self.mean));
        m.insert("std".into(), shape(&self.std));
        m.insert("count".into(), json!([self.count]));
        for ((_, key), q) in QUANTILES.iter().zip(&self.quantiles) {
            m.insert((*key).into(), shape(q));
        }
        Value::Object(m)
    }

    /// Each statistic's name and values, in [`to_json`](Self::to_json)'s order.
    pub fn named(&self) -> Vec<(&'static str, Vec<f64>)> {
        let mut out = vec![
            ("min", self.min.clone()),
            ("max", self.max.clone()),
            ("mean", self.mean.clone()),
            ("std", self.std.clone()),
            ("count", vec![self.count as f64]),
        ];
        for ((_, key), q) in QUANTILES.iter().zip(&self.quantiles) {
            out.push((key, q.clone()));
        }
        out
    }
}

struct Column {
    min: f64,
    max: f64,
    mean: f64,
    std: f64,
    quantiles: [f64; 5],
}

/// One dimension, as `RunningQuantileStats` fed a single batch: `x` holds each value with
/// how many times it occurs.
fn column_stats(x: &mut [(f64, u64)]) -> Column {
    let n: u64 = x.iter().map(|(_, w)| w).sum();
    if n == 0 {
        return Column {
            min: 0.0,
            max: 0.0,
            mean: 0.0,
            std: 0.0,
            quantiles: [0.0; 5],
        };
    }
    let nf = n as f64;
    let min = x.iter().map(|(v, _)| *v).fold(f64::INFINITY, f64::min);
    let max = x.iter().map(|(v, _)| *v).fold(f64::NEG_INFINITY, f64::max);
    let mean = x.iter().map(|(v, w)| v * *w as f64).sum::<f64>() / nf;
    if n < 2 {
        // `_compute_basic_stats`: the quantiles are the mean.
        return Column {
            min,
            max,
            mean,
            std: 0.0,
            quantiles: [mean; 5],
        };
    }
    let mean_sq = x.iter().map(|(v, w)| v * v * *w as f64).sum::<f64>() / nf;
    let std = (mean_sq - mean * mean).max(0.0).sqrt();
    // np.linspace(min - 1e-10, max + 1e-10, BINS + 1).
    let (lo, hi) = (min - 1e-10, max + 1e-10);
    let step = (hi - lo) / BINS as f64;
    let mut edges: Vec<f64> = (0..=BINS).map(|k| k as f64 * step + lo).collect();
    edges[BINS] = hi;
    // np.histogram: bin i holds edges[i] <= v < edges[i + 1], the last bin closed. Sorted
    // values walk the edges once.
    x.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut hist = vec![0u64; BINS];
    let mut bin = 0;
    for (v, w) in x.iter() {
        while bin + 1 < BINS && edges[bin + 1] <= *v {
            bin += 1;
        }
        hist[bin] += w;
    }
    let mut cumsum = Vec::with_capacity(BINS);
    let mut acc = 0u64;
    for h in &hist {
        acc += h;
        cumsum.push(acc as f64);
    }
    let mut quantiles = [0.0; 5];
    for (out, (q, _)) in quantiles.iter_mut().zip(QUANTILES) {
        let target = q * nf;
        // np.searchsorted(cumsum, target): the first bin whose cumulative count reaches it.
        let idx = cumsum.partition_point(|&c| c < target);
        *out = if idx == 0 {
            edges[0]
        } else if idx >= BINS {
            edges[BINS]
        } else {
            let before = cumsum[idx - 1];
            let inside = cumsum[idx] - before;
            if inside == 0.0 {
                edges[idx]
            } else {
                edges[idx] + (target - before) / inside * (edges[idx + 1] - edges[idx])
            }
        };
    }
    Column {
        min,
        max,
        mean,
        std,
        quantiles,
    }
}

/// The rows LeRobot samples an episode's frames at for image statistics
/// (`sample_indices`): between 100 and 10000 of them, `len^0.75`, evenly spread.
pub fn sample_indices(len: usize) -> Vec<usize> {
    if len == 0 {
        return Vec::new();
    }
    let min = 100.min(len);
    let n = min.max(((len as f64).powf(0.75) as usize).min(10_000));
    if n == 1 {
        return vec![0];
    }
    let last = (len - 1) as f64;
    // np.round(np.linspace(0, len - 1, n)): halves round to even.
    (0..n)
        .map(|k| {
            let v = if k == n - 1 {
                last
            } else {
                k as f64 * (last / (n - 1) as f64)
            };
            v.round_ties_even() as usize
        })
        .collect()
}

/// LeRobot's `auto_downsample_height_width`: the stride a frame is sampled at for its
/// statistics (a frame under 300 px is kept whole, else shrunk to about 150 px).
pub fn image_stride(width: u32, height: u32) -> usize {
    if width.max(height) < 300 {
        1
    } else if width > height {
        (width / 150) as usize
    } else {
        (height / 150) as usize
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_of_a_uniform_ramp_are_where_they_belong() {
        let x: Vec<f64> = (0..10_001).map(|k| k as f64 / 10_000.0).collect();
        let s = FeatureStats::of(&x, 1, x.len() as u64);
        assert_eq!((s.min[0], s.max[0]), (0.0, 1.0));
        assert!((s.mean[0] - 0.5).abs() < 1e-12);
        // The population std of a uniform grid on [0, 1]: sqrt(1/12 + 1/(6 * 10000)).
        assert!((s.std[0] - (1.0 / 12.0 + 1.0 / 60_000.0f64).sqrt()).abs() < 1e-6);
        for ((q, _), got) in QUANTILES.iter().zip(&s.quantiles) {
            assert!((got[0] - q).abs() < 2e-4, "{q}: {}", got[0]);
        }
    }

    #[test]
    fn aggregating_two_halves_gives_the_whole() {
        let x: Vec<f64> = (0..400).map(|k| ((k * 37) % 101) as f64).collect();
        let whole = FeatureStats::of(&x, 2, 200);
        let a = FeatureStats::of(&x[..200], 2, 100);
        let b = FeatureStats::of(&x[200..], 2, 100);
        let joined = FeatureStats::aggregate(&[a, b]).unwrap();
        assert_eq!(joined.count, 200);
        assert_eq!(
            (joined.min.clone(), joined.max.clone()),
            (whole.min.clone(), whole.max.clone())
        );
        for d in 0..2 {
            assert!((joined.mean[d] - whole.mean[d]).abs() < 1e-9);
            assert!((joined.std[d] - whole.std[d]).abs() < 1e-9);
        }
    }

    #[test]
    fn pixel_counts_give_the_stats_of_the_pixels() {
        let px: Vec<f64> = (0..3000).map(|k| ((k * 7919) % 256) as f64).collect();
        let mut counts = [[0u64; 256]; 1];
        for v in &px {
            counts[0][*v as usize] += 1;
        }
        let by_counts = FeatureStats::of_pixels(&counts, 10);
        let direct = FeatureStats::of(&px, 1, 10);
        assert_eq!(by_counts.count, 10);
        assert!((by_counts.mean[0] * 255.0 - direct.mean[0]).abs() < 1e-9);
        assert!((by_counts.std[0] * 255.0 - direct.std[0]).abs() < 1e-9);
        assert!((by_counts.quantiles[2][0] * 255.0 - direct.quantiles[2][0]).abs() < 1e-9);
    }

    #[test]
    fn sampled_rows_match_lerobots_heuristic() {
        assert_eq!(sample_indices(5), vec![0, 1, 2, 3, 4]);
        let s = sample_indices(600);
        // 600 rows: int(600^0.75) = 121 samples.
        assert_eq!(s.len(), 121);
        assert_eq!((s[0], s[120]), (0, 599));
        assert_eq!(sample_indices(1000).len(), 177);
        assert_eq!(image_stride(480, 480), 3);
        assert_eq!(image_stride(224, 224), 1);
    }
}
