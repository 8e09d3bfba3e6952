//! Seeded variation for the scripted experts, so that two demonstrations of the same task from the
//! same start differ: waypoint offsets, per-phase speeds and a small per-step action wobble.
//!
//! Every seed adds noise (there is no noise-free seed). The magnitudes are chosen per waypoint by
//! the skills: a few millimetres where the grasp or release is tight, centimetres in free space.
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The random source of one expert episode.
pub struct Jitter {
    rng: ChaCha8Rng,
}

impl Jitter {
    pub fn new(seed: u64) -> Self {
        // Mix the seed so that neighbouring seeds start from unrelated streams.
        Self { rng: ChaCha8Rng::seed_from_u64(seed ^ 0x5eed_e4be_7a11_0c0d) }
    }

    /// Uniform in [-a, a] (0 when `a` ≤ 0).
    pub fn sym(&mut self, a: f64) -> f64 {
        if a <= 0.0 {
            0.0
        } else {
            self.rng.random_range(-a..=a)
        }
    }

    /// Uniform in [lo, hi] (`lo` when the range is empty).
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        if hi <= lo {
            lo
        } else {
            self.rng.random_range(lo..=hi)
        }
    }

    /// A point offset by independent uniform noise: ±`xy` horizontally, ±`z` vertically.
    pub fn point(&mut self, p: [f64; 3], xy: f64, z: f64) -> [f64; 3] {
        [p[0] + self.sym(xy), p[1] + self.sym(xy), p[2] + self.sym(z)]
    }

    /// A speed factor: `base` scaled by a uniform factor in [1 − spread, 1], capped at 1.
    pub fn speed(&mut self, base: f64, spread: f64) -> f64 {
        (base * self.range(1.0 - spread.clamp(0.0, 0.9), 1.0)).min(1.0)
    }

    /// An integer in [lo, hi].
    pub fn count(&mut self, lo: usize, hi: usize) -> usize {
        if hi <= lo {
            lo
        } else {
            self.rng.random_range(lo..=hi)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_same_stream_other_seed_other_stream() {
        let (mut a, mut b, mut c) = (Jitter::new(3), Jitter::new(3), Jitter::new(4));
        let va: Vec<f64> = (0..8).map(|_| a.sym(1.0)).collect();
        let vb: Vec<f64> = (0..8).map(|_| b.sym(1.0)).collect();
        let vc: Vec<f64> = (0..8).map(|_| c.sym(1.0)).collect();
        assert_eq!(va, vb);
        assert_ne!(va, vc);
    }

    #[test]
    fn bounds_hold() {
        let mut j = Jitter::new(0);
        for _ in 0..1000 {
            let v = j.sym(0.01);
            assert!((-0.01..=0.01).contains(&v));
            let s = j.speed(0.8, 0.25);
            assert!((0.6 - 1e-12..=0.8 + 1e-12).contains(&s), "{s}");
            let n = j.count(2, 5);
            assert!((2..=5).contains(&n));
        }
        assert_eq!(j.sym(0.0), 0.0);
        assert_eq!(j.range(1.0, 1.0), 1.0);
        assert!(j.speed(2.0, 0.0) <= 1.0);
    }
}
