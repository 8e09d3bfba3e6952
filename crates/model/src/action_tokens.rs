//! OpenVLA-style discrete actions (paper §3: 7-DoF actions, 3 translation + 3 rotation + gripper).
//!
//! Dimensions 0..6 are normalised to [-1, 1] with per-dimension q01/q99 statistics and clipped;
//! the gripper (dim 6) is not normalised but binarised (-1 open, +1 close). Each normalised value
//! is digitised into `N_BINS` uniform bins over [-1, 1]; decoding returns the bin centre,
//! de-normalised (the gripper decodes to exactly -1 or +1). Pure functions, no tensors.

use crate::error::{ModelError, Result};
use serde::{Deserialize, Serialize};

/// Action dimensions per step (the sequence contract's `ACTION_DIM`, under its older name).
pub use crate::sequence::ACTION_DIM as ACTION_DIMS;
/// Uniform bins per dimension over [-1, 1].
pub use crate::sequence::N_BINS;
/// Index of the gripper dimension.
pub const GRIPPER_DIM: usize = 6;

/// Per-dimension 1st and 99th percentiles of the training actions.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ActionStats {
    pub q01: [f32; ACTION_DIMS],
    pub q99: [f32; ACTION_DIMS],
}

impl ActionStats {
    /// q01/q99 per dimension from a set of actions, with numpy's default (linear) quantiles.
    pub fn from_actions(actions: &[[f32; ACTION_DIMS]]) -> Result<Self> {
        if actions.is_empty() {
            return Err(ModelError::Config {
                field: "actions",
                msg: "cannot compute action statistics from zero actions".into(),
            });
        }
        let mut q01 = [0f32; ACTION_DIMS];
        let mut q99 = [0f32; ACTION_DIMS];
        let mut col = Vec::with_capacity(actions.len());
        for d in 0..ACTION_DIMS {
            col.clear();
            col.extend(actions.iter().map(|a| a[d]));
            if let Some(i) = col.iter().position(|v| !v.is_finite()) {
                return Err(ModelError::Config {
                    field: "actions",
                    msg: format!("action {i} has a non-finite value in dimension {d}"),
                });
            }
            col.sort_by(f32::total_cmp);
            q01[d] = quantile_sorted(&col, 0.01);
            q99[d] = quantile_sorted(&col, 0.99);
        }
        Ok(Self { q01, q99 })
    }

    /// Checks that every statistic is finite and q01 <= q99.
    pub fn validate(&self) -> Result<()> {
        for d in 0..ACTION_DIMS {
            let (lo, hi) = (self.q01[d], self.q99[d]);
            if !lo.is_finite() || !hi.is_finite() || lo > hi {
                return Err(ModelError::Config {
                    field: "action_stats",
                    msg: format!("dimension {d}: q01 {lo} / q99 {hi} must be finite with q01 <= q99"),
                });
            }
        }
        Ok(())
    }
}

/// Linear-interpolation quantile of a sorted, non-empty slice (numpy's default method).
pub fn quantile_sorted(sorted: &[f32], q: f64) -> f32 {
    let pos = q.clamp(0.0, 1.0) * (sorted.len() - 1) as f64;
    let lo = pos.floor() as usize;
    let hi = (lo + 1).min(sorted.len() - 1);
    let frac = pos - lo as f64;
    (sorted[lo] as f64 * (1.0 - frac) + sorted[hi] as f64 * frac) as f32
}

/// Maps continuous 7-D actions to `N_BINS`-way tokens and back.
#[derive(Clone, Debug, PartialEq)]
pub struct ActionTokenizer {
    stats: ActionStats,
}

impl ActionTokenizer {
    /// Builds the tokenizer, rejecting invalid statistics.
    pub fn new(stats: ActionStats) -> Result<Self> {
        stats.validate()?;
        Ok(Self { stats })
    }

    pub fn stats(&self) -> &ActionStats {
        &self.stats
    }

    /// Width of one bin in normalised units.
    pub fn bin_width() -> f32 {
        2.0 / N_BINS as f32
    }

    /// Normalised value of one dimension, in [-1, 1].
    pub fn normalize(&self, dim: usize, x: f32) -> f32 {
        if dim == GRIPPER_DIM {
            return if x > 0.0 { 1.0 } else { -1.0 };
        }
        let (lo, hi) = (self.stats.q01[dim], self.stats.q99[dim]);
        if hi - lo < 1e-8 {
            return 0.0;
        }
        (2.0 * (x - lo) / (hi - lo) - 1.0).clamp(-1.0, 1.0)
    }

    /// Inverse of `normalize` for values in [-1, 1] (the gripper is re-binarised).
    pub fn denormalize(&self, dim: usize, v: f32) -> f32 {
        if dim == GRIPPER_DIM {
            return if v > 0.0 { 1.0 } else { -1.0 };
        }
        let (lo, hi) = (self.stats.q01[dim], self.stats.q99[dim]);
        if hi - lo < 1e-8 {
            return lo;
        }
        (v + 1.0) * 0.5 * (hi - lo) + lo
    }

    /// Bin of a normalised value: floor((v + 1) / width), clamped to the last bin at v = 1.
    pub fn bin_of(v: f32) -> u32 {
        let b = ((v + 1.0) / Self::bin_width()).floor();
        b.clamp(0.0, (N_BINS - 1) as f32) as u32
    }

    /// Centre of a bin in normalised units.
    pub fn bin_center(bin: u32) -> f32 {
        -1.0 + (bin.min(N_BINS as u32 - 1) as f32 + 0.5) * Self::bin_width()
    }

    /// Continuous action -> 7 tokens in 0..N_BINS.
    pub fn encode(&self, action: &[f32; ACTION_DIMS]) -> [u32; ACTION_DIMS] {
        std::array::from_fn(|d| Self::bin_of(self.normalize(d, action[d])))
    }

    /// 7 tokens -> continuous action (bin centres, de-normalised; gripper exactly +-1).
    pub fn decode(&self, tokens: &[u32; ACTION_DIMS]) -> [f32; ACTION_DIMS] {
        std::array::from_fn(|d| self.denormalize(d, Self::bin_center(tokens[d])))
    }
}

/// The median bin of one token's logits: the first bin where the softmax CDF reaches 1/2.
///
/// Why next to argmax: a chunk slot whose timing is uncertain (still descending, or already
/// stopped) has a spread-out mass over the descent speeds and a sharp peak at "zero"; argmax
/// takes the peak even when most of the mass says "keep moving", so the arm stops early. The
/// median is the L1-optimal point (what OpenVLA-OFT's L1 head regresses to).
pub fn median_bin(logits: &[f32]) -> u32 {
    let max = logits.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let e: Vec<f64> = logits.iter().map(|&l| f64::from(l - max).exp()).collect();
    let total: f64 = e.iter().sum();
    let mut acc = 0.0;
    for (i, v) in e.iter().enumerate() {
        acc += v;
        if acc >= 0.5 * total {
            return i as u32;
        }
    }
    logits.len().saturating_sub(1) as u32
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    #[test]
    fn the_median_bin_follows_the_mass_not_the_peak() {
        // 40% on one sharp bin (3), 60% spread over bins 5..=9: argmax is 3, the median 5.
        let mut p = [1e-9f64; 16];
        p[3] = 0.4;
        for b in p.iter_mut().take(10).skip(5) {
            *b = 0.12;
        }
        let logits: Vec<f32> = p.iter().map(|v| v.ln() as f32).collect();
        let argmax = logits.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1)).unwrap().0;
        assert_eq!(argmax, 3);
        assert_eq!(median_bin(&logits), 5, "CDF 0.40 at bin 3, 0.52 at bin 5");
        // One dominant bin is its own median; a uniform row's median is its middle.
        assert_eq!(median_bin(&[0.0, 9.0, 0.0, 0.0]), 1);
        assert_eq!(median_bin(&[0.0; 10]), 4);
    }

    fn stats() -> ActionStats {
        ActionStats { q01: [-0.9, -0.5, -1.0, -0.1, -0.2, -0.3, -1.0], q99: [0.9, 0.7, 0.5, 0.1, 0.25, 0.3, 1.0] }
    }

    #[test]
    fn round_trip_error_is_within_half_a_bin() {
        let tok = ActionTokenizer::new(stats()).unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        for _ in 0..10_000 {
            let a: [f32; 7] = std::array::from_fn(|d| {
                let (lo, hi) = (stats().q01[d], stats().q99[d]);
                rng.random_range(lo..=hi)
            });
            let back = tok.decode(&tok.encode(&a));
            for d in 0..GRIPPER_DIM {
                let half_bin = 0.5 * ActionTokenizer::bin_width() * 0.5 * (stats().q99[d] - stats().q01[d]);
                assert!((back[d] - a[d]).abs() <= half_bin * 1.0001 + 1e-6, "dim {d}: {} vs {}", a[d], back[d]);
            }
            assert_eq!(back[GRIPPER_DIM], if a[GRIPPER_DIM] > 0.0 { 1.0 } else { -1.0 });
        }
    }

    #[test]
    fn out_of_range_values_clip_to_the_end_bins() {
        let tok = ActionTokenizer::new(stats()).unwrap();
        let t = tok.encode(&[5.0, -5.0, 0.5, 0.1, -0.2, 0.0, 0.3]);
        assert_eq!(t[0], 255);
        assert_eq!(t[1], 0);
        assert_eq!(t[2], 255); // exactly q99 lands in the last bin
        assert_eq!(t[4], 0); // exactly q01 lands in the first bin
        assert_eq!(t[6], 255); // gripper close
        assert_eq!(tok.encode(&[0.0; 7])[6], 0); // gripper 0 counts as open
    }

    #[test]
    fn bins_are_uniform_and_centres_inside() {
        for b in 0..N_BINS as u32 {
            let c = ActionTokenizer::bin_center(b);
            assert_eq!(ActionTokenizer::bin_of(c), b);
        }
        assert_eq!(ActionTokenizer::bin_of(-1.0), 0);
        assert_eq!(ActionTokenizer::bin_of(1.0), 255);
        assert_eq!(ActionTokenizer::bin_of(0.0), 128);
    }

    #[test]
    fn degenerate_dimension_decodes_to_its_value() {
        let mut s = stats();
        s.q01[3] = 0.25;
        s.q99[3] = 0.25;
        let tok = ActionTokenizer::new(s).unwrap();
        let back = tok.decode(&tok.encode(&[0.0, 0.0, 0.0, 0.25, 0.0, 0.0, -1.0]));
        assert_eq!(back[3], 0.25);
    }

    #[test]
    fn stats_from_actions_match_numpy_quantiles() {
        // numpy.quantile(np.arange(101), [0.01, 0.99]) == [1.0, 99.0]
        let acts: Vec<[f32; 7]> = (0..=100).map(|i| [i as f32; 7]).collect();
        let s = ActionStats::from_actions(&acts).unwrap();
        assert_eq!(s.q01, [1.0; 7]);
        assert_eq!(s.q99, [99.0; 7]);
        // numpy.quantile([0, 10], 0.01) == 0.1
        assert!((quantile_sorted(&[0.0, 10.0], 0.01) - 0.1).abs() < 1e-6);
        assert!(ActionStats::from_actions(&[]).is_err());
        assert!(ActionStats::from_actions(&[[f32::NAN; 7]]).is_err());
    }

    #[test]
    fn invalid_stats_are_rejected_and_stats_serialize() {
        let mut s = stats();
        s.q01[0] = 2.0;
        assert!(ActionTokenizer::new(s).is_err());
        let js = serde_json::to_string(&stats()).unwrap();
        assert_eq!(serde_json::from_str::<ActionStats>(&js).unwrap(), stats());
    }
}
