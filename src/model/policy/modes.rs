//! How the samples of one window group into modes: the check that a diffusion policy
//! keeps several futures apart (and how often it takes each) instead of averaging them.

use serde::Serialize;

/// One group of samples.
#[derive(Debug, Clone, Serialize)]
pub struct Mode {
    /// Fraction of all samples in this mode (its core, without the ones in between).
    pub share: f64,
    /// RMS distance of its samples from its centre (radians).
    pub spread_rad: f64,
    /// The mean trajectory of its samples, `[F * 20]`.
    #[serde(skip)]
    pub center: Vec<f32>,
}

/// The modes of a set of samples, largest first, and the share that fell between them.
#[derive(Debug, Clone, Serialize)]
pub struct Modes {
    pub modes: Vec<Mode>,
    pub between: f64,
}

impl std::fmt::Display for Modes {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let parts: Vec<String> = self
            .modes
            .iter()
            .map(|m| format!("{:.0}% (spread {:.3} rad)", 100.0 * m.share, m.spread_rad))
            .collect();
        write!(
            f,
            "{} mode{}: {}; {:.0}% between",
            self.modes.len(),
            if self.modes.len() == 1 { "" } else { "s" },
            parts.join(", "),
            100.0 * self.between
        )
    }
}

/// RMS difference of two trajectories.
fn distance(a: &[f32], b: &[f32]) -> f64 {
    (super::sample::mse(a, b)).sqrt()
}

/// Lloyd's k-means from farthest-point seeds: deterministic, `k` centres.
fn kmeans(samples: &[&[f32]], k: usize) -> (Vec<Vec<f32>>, Vec<usize>) {
    let dims = samples[0].len();
    let mean: Vec<f32> = (0..dims)
        .map(|d| samples.iter().map(|s| s[d]).sum::<f32>() / samples.len() as f32)
        .collect();
    // The first seed is the sample farthest from the mean (an extreme, not the middle of a
    // smear between modes), each next one the sample farthest from the seeds so far.
    let farthest_from_mean = (0..samples.len())
        .max_by(|&a, &b| distance(samples[a], &mean).total_cmp(&distance(samples[b], &mean)))
        .unwrap_or(0);
    let mut centers = vec![samples[farthest_from_mean].to_vec()];
    while centers.len() < k {
        let far = (0..samples.len())
            .max_by(|&a, &b| {
                let da = centers
                    .iter()
                    .map(|c| distance(samples[a], c))
                    .fold(f64::MAX, f64::min);
                let db = centers
                    .iter()
                    .map(|c| distance(samples[b], c))
                    .fold(f64::MAX, f64::min);
                da.total_cmp(&db)
            })
            .unwrap_or(0);
        centers.push(samples[far].to_vec());
    }
    let mut assign = vec![0usize; samples.len()];
    for _ in 0..50 {
        let next: Vec<usize> = samples
            .iter()
            .map(|s| {
                (0..k)
                    .min_by(|&a, &b| distance(s, &centers[a]).total_cmp(&distance(s, &centers[b])))
                    .unwrap_or(0)
            })
            .collect();
        let done = next == assign;
        assign = next;
        for (c, center) in centers.iter_mut().enumerate() {
            let members: Vec<&[f32]> = (0..samples.len())
                .filter(|&i| assign[i] == c)
                .map(|i| samples[i])
                .collect();
            if members.is_empty() {
                continue;
            }
            for (d, v) in center.iter_mut().enumerate() {
                *v = members.iter().map(|m| m[d]).sum::<f32>() / members.len() as f32;
            }
        }
        if done {
            break;
        }
    }
    (centers, assign)
}

/// A group with fewer samples than this is not a mode of its own.
const MIN_SHARE: f64 = 0.1;

/// Group `n` samples (`per` values each, radians) into up to three modes: the largest `k`
/// whose centres all lie at least four times their spreads apart, each holding at least
/// `MIN_SHARE` of the samples. A sample farther from its centre than a third of the way
/// to the nearest other centre counts as between.
pub fn modes(flat: &[f32], per: usize) -> Modes {
    let samples: Vec<&[f32]> = flat.chunks_exact(per.max(1)).collect();
    if samples.is_empty() {
        return Modes {
            modes: Vec::new(),
            between: 0.0,
        };
    }
    let n = samples.len() as f64;
    let mut best: Option<Modes> = None;
    for k in 1..=3.min(samples.len()) {
        let (centers, assign) = kmeans(&samples, k);
        let spread = |c: usize| {
            let d: Vec<f64> = (0..samples.len())
                .filter(|&i| assign[i] == c)
                .map(|i| distance(samples[i], &centers[c]).powi(2))
                .collect();
            (d.iter().sum::<f64>() / d.len().max(1) as f64).sqrt()
        };
        let spreads: Vec<f64> = (0..k).map(spread).collect();
        let gap = |a: usize| {
            (0..k)
                .filter(|&b| b != a)
                .map(|b| distance(&centers[a], &centers[b]))
                .fold(f64::MAX, f64::min)
        };
        let sizes: Vec<usize> = (0..k)
            .map(|c| assign.iter().filter(|&&a| a == c).count())
            .collect();
        let separated = (0..k).all(|a| {
            k == 1 || (gap(a) >= 4.0 * spreads[a].max(1e-6) && sizes[a] as f64 >= MIN_SHARE * n)
        });
        if !separated {
            break;
        }
        let mut between = 0usize;
        let mut counts = vec![0usize; k];
        for (i, s) in samples.iter().enumerate() {
            let c = assign[i];
            if k > 1 && distance(s, &centers[c]) > gap(c) / 3.0 {
                between += 1;
            } else {
                counts[c] += 1;
            }
        }
        let mut modes: Vec<Mode> = (0..k)
            .map(|c| Mode {
                share: counts[c] as f64 / n,
                spread_rad: spreads[c],
                center: centers[c].clone(),
            })
            .collect();
        modes.sort_by(|a, b| b.share.total_cmp(&a.share));
        best = Some(Modes {
            modes,
            between: between as f64 / n,
        });
    }
    best.unwrap_or(Modes {
        modes: Vec::new(),
        between: 0.0,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::SplitMix;

    /// `n` noisy copies of `center`.
    fn around(rng: &mut SplitMix, center: f32, n: usize, per: usize, out: &mut Vec<f32>) {
        for _ in 0..n {
            out.extend((0..per).map(|_| center + 0.01 * rng.gaussian() as f32));
        }
    }

    #[test]
    fn two_groups_and_some_in_between_are_told_apart() {
        let mut rng = SplitMix(4);
        let mut flat = Vec::new();
        around(&mut rng, 0.3, 60, 8, &mut flat);
        around(&mut rng, -0.3, 30, 8, &mut flat);
        // A smear between them, as a sampler that has not decided leaves.
        for _ in 0..8 {
            let c = rng.uniform(-0.1, 0.1) as f32;
            around(&mut rng, c, 1, 8, &mut flat);
        }
        let m = modes(&flat, 8);
        assert_eq!(m.modes.len(), 2, "{m}");
        assert!((m.modes[0].share - 0.6).abs() < 0.04, "{m}");
        assert!((m.modes[1].share - 0.3).abs() < 0.04, "{m}");
        assert!(m.between > 0.02 && m.between <= 0.1, "{m}");
        assert!(m.modes[0].center.iter().all(|&v| (v - 0.3).abs() < 0.05));
    }

    #[test]
    fn one_blob_is_one_mode() {
        let mut rng = SplitMix(5);
        let mut flat = Vec::new();
        around(&mut rng, 0.1, 50, 8, &mut flat);
        let m = modes(&flat, 8);
        assert_eq!(m.modes.len(), 1, "{m}");
        assert_eq!(m.between, 0.0);
    }
}
