//! Action normalization statistics over every frame of the training set: per dimension
//! q01 / q99 (exact quantiles, linear interpolation as numpy's default), mean, std
//! (population, ddof = 0 as `np.std`), min, max. The q01/q99 bounds are what OpenVLA-style
//! policies (miniVLA, the paper's testbed, §V-A) map to [-1, 1] before binning actions.
//!
//! [`NormStatsBuilder`] takes one demo's action array at a time (so a loader can stream
//! files), keeps the values (7 floats per frame; exact quantiles need them all) and
//! computes everything in f64 at [`NormStatsBuilder::finish`]. [`NormStats`] is saved as
//! JSON with each run.

use std::path::Path;

use ndarray::ArrayView2;
use serde::{Deserialize, Serialize};

use crate::error::{DataError, Result};
use crate::json_io::{read_json, write_json_atomic};

/// LIBERO's action size: Δposition (3), Δrotation (3), gripper (1).
pub const ACTION_DIM: usize = 7;
/// Added to q99 − q01 when normalizing (as OpenVLA) so a constant dimension stays finite.
pub const NORM_EPS: f32 = 1e-8;

/// Per-dimension statistics of the training actions.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NormStats {
    pub q01: Vec<f32>,
    pub q99: Vec<f32>,
    pub mean: Vec<f32>,
    pub std: Vec<f32>,
    pub min: Vec<f32>,
    pub max: Vec<f32>,
    /// Number of frames the statistics were computed over.
    pub frames: usize,
    /// Number of demos pushed.
    pub demos: usize,
}

/// Quantile `q` ∈ [0, 1] of ascending `sorted` values with numpy's default ("linear")
/// rule: position h = (n − 1) q, value x[⌊h⌋] + (h − ⌊h⌋)(x[⌊h⌋+1] − x[⌊h⌋]).
/// Returns NaN for an empty slice.
pub fn quantile_linear(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let h = (sorted.len() - 1) as f64 * q.clamp(0.0, 1.0);
    let lo = h.floor() as usize;
    let hi = (lo + 1).min(sorted.len() - 1);
    sorted[lo] + (h - lo as f64) * (sorted[hi] - sorted[lo])
}

/// Accumulates action frames demo by demo.
#[derive(Debug, Clone)]
pub struct NormStatsBuilder {
    columns: Vec<Vec<f32>>,
    demos: usize,
}

impl NormStatsBuilder {
    /// A builder for `dims`-dimensional actions (normally [`ACTION_DIM`]).
    pub fn new(dims: usize) -> Self {
        NormStatsBuilder { columns: vec![Vec::new(); dims], demos: 0 }
    }

    pub fn dims(&self) -> usize {
        self.columns.len()
    }

    pub fn frames(&self) -> usize {
        self.columns.first().map_or(0, Vec::len)
    }

    /// Add one demo's actions, shape [T, dims]. `source` names the demo in errors
    /// (e.g. `file.hdf5:data/demo_3/actions`). Nothing is added if any value is bad.
    pub fn push_demo(&mut self, source: &str, actions: ArrayView2<'_, f32>) -> Result<()> {
        let (t, d) = actions.dim();
        if d != self.dims() {
            return Err(self.err(source, format!("actions have shape [{t}, {d}], expected [T, {}]", self.dims())));
        }
        if let Some(((row, col), v)) = actions.indexed_iter().find(|(_, v)| !v.is_finite()) {
            return Err(self.err(source, format!("frame {row} dimension {col} is {v}")));
        }
        for (col, column) in self.columns.iter_mut().enumerate() {
            column.extend(actions.column(col).iter().copied());
        }
        self.demos += 1;
        Ok(())
    }

    /// Add one demo given as a row-major flat slice of T × dims values.
    pub fn push_flat(&mut self, source: &str, actions: &[f32]) -> Result<()> {
        let d = self.dims().max(1);
        if !actions.len().is_multiple_of(d) {
            return Err(self.err(source, format!("{} values are not a whole number of {d}-D actions", actions.len())));
        }
        let view =
            ArrayView2::from_shape((actions.len() / d, d), actions).map_err(|e| self.err(source, e.to_string()))?;
        self.push_demo(source, view)
    }

    fn err(&self, source: &str, reason: String) -> DataError {
        DataError::Stats { source_name: source.to_string(), reason }
    }

    /// Compute the statistics; errors if no frame was pushed.
    pub fn finish(self) -> Result<NormStats> {
        let frames = self.frames();
        if frames == 0 || self.dims() == 0 {
            return Err(self.err("training set", "no action frames to compute statistics over".into()));
        }
        let mut s = NormStats {
            q01: vec![],
            q99: vec![],
            mean: vec![],
            std: vec![],
            min: vec![],
            max: vec![],
            frames,
            demos: self.demos,
        };
        for column in &self.columns {
            let mut v: Vec<f64> = column.iter().map(|&x| f64::from(x)).collect();
            v.sort_unstable_by(f64::total_cmp);
            let n = v.len() as f64;
            let mean = v.iter().sum::<f64>() / n;
            let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n;
            s.q01.push(quantile_linear(&v, 0.01) as f32);
            s.q99.push(quantile_linear(&v, 0.99) as f32);
            s.mean.push(mean as f32);
            s.std.push(var.sqrt() as f32);
            s.min.push(v[0] as f32);
            s.max.push(v[v.len() - 1] as f32);
        }
        Ok(s)
    }
}

/// The usual normalization mask: every dimension but the last (the gripper, already ±1).
pub fn default_mask(dims: usize) -> Vec<bool> {
    (0..dims).map(|i| i + 1 < dims).collect()
}

impl NormStats {
    pub fn dims(&self) -> usize {
        self.q01.len()
    }

    /// Map masked dimensions to [-1, 1] by the q01/q99 bounds (clipped); others unchanged.
    /// `action` and `mask` must have [`NormStats::dims`] entries (extra entries are ignored).
    pub fn normalize(&self, action: &mut [f32], mask: &[bool]) {
        for (i, a) in action.iter_mut().enumerate().take(self.dims()) {
            if mask.get(i).copied().unwrap_or(false) {
                let (lo, hi) = (self.q01[i], self.q99[i]);
                *a = (2.0 * (*a - lo) / (hi - lo + NORM_EPS) - 1.0).clamp(-1.0, 1.0);
            }
        }
    }

    /// Inverse of [`NormStats::normalize`] on masked dimensions (no clipping).
    pub fn unnormalize(&self, action: &mut [f32], mask: &[bool]) {
        for (i, a) in action.iter_mut().enumerate().take(self.dims()) {
            if mask.get(i).copied().unwrap_or(false) {
                let (lo, hi) = (self.q01[i], self.q99[i]);
                *a = 0.5 * (*a + 1.0) * (hi - lo) + lo;
            }
        }
    }

    pub fn save(&self, path: &Path) -> Result<()> {
        write_json_atomic(path, self)
    }

    /// Read a saved file, checking that every field has the same length, values are
    /// finite and q01 <= q99.
    pub fn load(path: &Path) -> Result<NormStats> {
        let stats: NormStats = read_json(path)?;
        let fail = |reason: String| DataError::Stats { source_name: path.display().to_string(), reason };
        let d = stats.dims();
        for (field, v) in
            [("q99", &stats.q99), ("mean", &stats.mean), ("std", &stats.std), ("min", &stats.min), ("max", &stats.max)]
        {
            if v.len() != d {
                return Err(fail(format!("field {field} has {} entries but q01 has {d}", v.len())));
            }
        }
        let all = [&stats.q01, &stats.q99, &stats.mean, &stats.std, &stats.min, &stats.max];
        if all.iter().any(|v| v.iter().any(|x| !x.is_finite())) {
            return Err(fail("non-finite value".into()));
        }
        if let Some(i) = (0..d).find(|&i| stats.q01[i] > stats.q99[i]) {
            return Err(fail(format!("dimension {i}: q01 {} > q99 {}", stats.q01[i], stats.q99[i])));
        }
        Ok(stats)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::array;

    #[test]
    fn quantiles_match_numpy_linear() {
        // np.quantile([1, 2, 3, 4], [0.01, 0.5, 0.99]) = [1.03, 2.5, 3.97]
        let v = [1.0, 2.0, 3.0, 4.0];
        assert!((quantile_linear(&v, 0.01) - 1.03).abs() < 1e-12);
        assert!((quantile_linear(&v, 0.5) - 2.5).abs() < 1e-12);
        assert!((quantile_linear(&v, 0.99) - 3.97).abs() < 1e-12);
        assert_eq!(quantile_linear(&[5.0], 0.99), 5.0);
        assert_eq!(quantile_linear(&v, 1.0), 4.0);
        assert!(quantile_linear(&[], 0.5).is_nan());
    }

    #[test]
    fn statistics_over_demos_by_hand() {
        // Dimension 0 over the two demos: 0..=100 (101 values) → q01 = 1, q99 = 99,
        // mean 50, population std sqrt((101² − 1) / 12) = sqrt(850).
        // Dimension 1: constant 2 except one −1 → min −1, max 2.
        let mut b = NormStatsBuilder::new(2);
        let first: Vec<f32> = (0..=60).flat_map(|i| [i as f32, if i == 7 { -1.0 } else { 2.0 }]).collect();
        b.push_flat("demo_0", &first).unwrap();
        let second = ndarray::Array2::from_shape_fn((40, 2), |(r, c)| if c == 0 { (61 + r) as f32 } else { 2.0 });
        b.push_demo("demo_1", second.view()).unwrap();
        let s = b.finish().unwrap();
        assert_eq!((s.frames, s.demos), (101, 2));
        assert!((s.q01[0] - 1.0).abs() < 1e-6 && (s.q99[0] - 99.0).abs() < 1e-6);
        assert!((s.mean[0] - 50.0).abs() < 1e-5);
        assert!((s.std[0] - 850f32.sqrt()).abs() < 1e-4);
        assert_eq!((s.min[0], s.max[0]), (0.0, 100.0));
        assert_eq!((s.min[1], s.max[1]), (-1.0, 2.0));
        // q01 of dim 1: sorted [-1, 2, 2, ...], h = 1.0 → 2.0.
        assert_eq!(s.q01[1], 2.0);
        let mean1 = (100.0 * 2.0 - 1.0) / 101.0;
        assert!((f64::from(s.mean[1]) - mean1).abs() < 1e-6);
    }

    #[test]
    fn bad_input_names_the_demo() {
        let mut b = NormStatsBuilder::new(ACTION_DIM);
        let msg = b.push_demo("f.hdf5:demo_2", array![[0.0f32, 1.0]].view()).unwrap_err().to_string();
        assert!(msg.contains("f.hdf5:demo_2") && msg.contains("[1, 2]"), "{msg}");
        let mut bad = vec![0.0f32; 14];
        bad[9] = f32::NAN;
        let msg = b.push_flat("demo_5", &bad).unwrap_err().to_string();
        assert!(msg.contains("demo_5") && msg.contains("frame 1 dimension 2"), "{msg}");
        assert!(b.push_flat("demo_6", &[0.0; 8]).is_err());
        assert_eq!(b.frames(), 0);
        assert!(b.finish().is_err());
    }

    #[test]
    fn normalize_round_trip_and_json() {
        let mut b = NormStatsBuilder::new(3);
        let data: Vec<f32> =
            (0..=100).flat_map(|i| [i as f32, -(i as f32) / 10.0, if i % 2 == 0 { -1.0 } else { 1.0 }]).collect();
        b.push_flat("d", &data).unwrap();
        let s = b.finish().unwrap();
        let mask = default_mask(3);
        assert_eq!(mask, [true, true, false]);
        let mut a = [50.0f32, -5.0, 1.0];
        s.normalize(&mut a, &mask);
        assert!(a[0].abs() < 1e-5 && a[1].abs() < 1e-5 && a[2] == 1.0, "{a:?}");
        let mut far = [1000.0f32, -1000.0, -1.0];
        s.normalize(&mut far, &mask);
        assert_eq!(far, [1.0, -1.0, -1.0]);
        let mut x = [20.0f32, -3.0, 1.0];
        let orig = x;
        s.normalize(&mut x, &mask);
        s.unnormalize(&mut x, &mask);
        for (u, v) in x.iter().zip(orig) {
            assert!((u - v).abs() < 1e-4, "{x:?} vs {orig:?}");
        }
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("norm_stats.json");
        s.save(&path).unwrap();
        assert_eq!(NormStats::load(&path).unwrap(), s);
        let mut broken = s.clone();
        broken.q99.pop();
        broken.save(&path).unwrap();
        let msg = NormStats::load(&path).unwrap_err().to_string();
        assert!(msg.contains("norm_stats.json") && msg.contains("q99"), "{msg}");
    }
}
