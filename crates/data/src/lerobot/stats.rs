//! `meta/stats.json` statistics as LeRobot writes them: per feature `min`, `max`, `mean`, `std`,
//! `count` and the quantiles `q01`, `q10`, `q50`, `q90`, `q99` (vectors: one value per
//! dimension; images: per channel of values scaled to [0, 1], shaped `[3, 1, 1]`).

use serde_json::{json, Value};

use crate::format::Image;

/// Per-dimension statistics of a vector feature (all values kept: quantiles need them, and a
/// LIBERO-sized dataset has a few million).
#[derive(Debug, Clone)]
pub struct FeatureStats {
    dims: Vec<Vec<f32>>,
}

/// The `q`-quantile of sorted values by linear interpolation (numpy's default). Pure function.
pub fn quantile(sorted: &[f32], q: f64) -> f64 {
    match sorted.len() {
        0 => f64::NAN,
        n => {
            let pos = q * (n - 1) as f64;
            let lo = pos.floor() as usize;
            let hi = pos.ceil() as usize;
            let w = pos - lo as f64;
            f64::from(sorted[lo]) * (1.0 - w) + f64::from(sorted[hi]) * w
        }
    }
}

const QUANTILES: [(&str, f64); 5] = [("q01", 0.01), ("q10", 0.10), ("q50", 0.50), ("q90", 0.90), ("q99", 0.99)];

impl FeatureStats {
    pub fn new(dim: usize) -> Self {
        Self { dims: vec![Vec::new(); dim] }
    }

    pub fn push(&mut self, row: &[f32]) {
        for (d, &v) in self.dims.iter_mut().zip(row) {
            d.push(v);
        }
    }

    pub fn to_json(&self) -> Value {
        let mut cols: Vec<Vec<f32>> = self.dims.clone();
        for c in &mut cols {
            c.sort_by(f32::total_cmp);
        }
        let per = |f: &dyn Fn(&[f32]) -> f64| -> Vec<f64> { cols.iter().map(|c| f(c)).collect() };
        let mean = |c: &[f32]| c.iter().map(|&v| f64::from(v)).sum::<f64>() / c.len().max(1) as f64;
        let std = |c: &[f32]| {
            let m = mean(c);
            (c.iter().map(|&v| (f64::from(v) - m).powi(2)).sum::<f64>() / c.len().max(1) as f64).sqrt()
        };
        let mut o = serde_json::Map::new();
        o.insert("min".into(), json!(per(&|c| c.first().map_or(f64::NAN, |&v| f64::from(v)))));
        o.insert("max".into(), json!(per(&|c| c.last().map_or(f64::NAN, |&v| f64::from(v)))));
        o.insert("mean".into(), json!(per(&mean)));
        o.insert("std".into(), json!(per(&std)));
        o.insert("count".into(), json!([cols.first().map_or(0, Vec::len)]));
        for (name, q) in QUANTILES {
            o.insert(name.into(), json!(per(&|c| quantile(c, q))));
        }
        Value::Object(o)
    }
}

/// Per-channel statistics of frames, values in [0, 1].
#[derive(Debug, Clone)]
pub struct ImageStats {
    hist: [[u64; 256]; 3],
    frames: u64,
}

impl Default for ImageStats {
    fn default() -> Self {
        Self { hist: [[0; 256]; 3], frames: 0 }
    }
}

impl ImageStats {
    pub fn push(&mut self, img: &Image) {
        for px in img.data.chunks_exact(3) {
            for (h, &v) in self.hist.iter_mut().zip(px) {
                h[v as usize] += 1;
            }
        }
        self.frames += 1;
    }

    pub fn merge(&mut self, o: &ImageStats) {
        for (h, oh) in self.hist.iter_mut().zip(&o.hist) {
            for (a, b) in h.iter_mut().zip(oh) {
                *a += b;
            }
        }
        self.frames += o.frames;
    }

    fn channel(&self, c: usize, f: impl Fn(&[u64; 256], u64) -> f64) -> Value {
        let n: u64 = self.hist[c].iter().sum();
        json!([[f(&self.hist[c], n)]])
    }

    pub fn to_json(&self) -> Value {
        let q = |h: &[u64; 256], n: u64, q: f64| -> f64 {
            let target = (q * n.saturating_sub(1) as f64).round() as u64;
            let mut acc = 0u64;
            for (v, &k) in h.iter().enumerate() {
                acc += k;
                if acc > target {
                    return v as f64 / 255.0;
                }
            }
            1.0
        };
        let mean = |h: &[u64; 256], n: u64| {
            h.iter().enumerate().map(|(v, &k)| v as f64 * k as f64).sum::<f64>() / (255.0 * n.max(1) as f64)
        };
        let std = |h: &[u64; 256], n: u64| {
            let m = mean(h, n);
            (h.iter().enumerate().map(|(v, &k)| (v as f64 / 255.0 - m).powi(2) * k as f64).sum::<f64>()
                / n.max(1) as f64)
                .sqrt()
        };
        let ch = |f: &dyn Fn(&[u64; 256], u64) -> f64| -> Value {
            Value::Array((0..3).map(|c| self.channel(c, f)).collect())
        };
        let mut o = serde_json::Map::new();
        o.insert("min".into(), ch(&|h, _| h.iter().position(|&k| k > 0).unwrap_or(0) as f64 / 255.0));
        o.insert("max".into(), ch(&|h, _| h.iter().rposition(|&k| k > 0).unwrap_or(0) as f64 / 255.0));
        o.insert("mean".into(), ch(&mean));
        o.insert("std".into(), ch(&std));
        o.insert("count".into(), json!([self.frames]));
        for (name, qq) in QUANTILES {
            o.insert(name.into(), ch(&|h, n| q(h, n, qq)));
        }
        Value::Object(o)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_interpolate_like_numpy() {
        let v = [1.0f32, 2.0, 3.0, 4.0];
        assert_eq!(quantile(&v, 0.0), 1.0);
        assert_eq!(quantile(&v, 1.0), 4.0);
        assert!((quantile(&v, 0.5) - 2.5).abs() < 1e-12);
        let mut s = FeatureStats::new(2);
        s.push(&[1.0, -1.0]);
        s.push(&[3.0, 1.0]);
        let j = s.to_json();
        assert_eq!(j["mean"], json!([2.0, 0.0]));
        assert_eq!(j["std"], json!([1.0, 1.0]));
        assert_eq!(j["count"], json!([2]));
    }

    #[test]
    fn image_stats_are_per_channel_in_unit_range() {
        let img = Image::new(1, 2, vec![0, 255, 51, 255, 255, 51]).unwrap();
        let mut s = ImageStats::default();
        s.push(&img);
        let j = s.to_json();
        assert_eq!(j["mean"][0], json!([[0.5]]));
        assert_eq!(j["mean"][1], json!([[1.0]]));
        assert_eq!(j["min"][2], json!([[0.2]]));
    }
}
