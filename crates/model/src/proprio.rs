//! Proprioception statistics: the proprio token's input `[ee_pos(3), ee_axis_angle(3),
//! gripper_qpos(2)]` is standardised per dimension with the training set's mean and standard
//! deviation before the linear layer, as LeRobot and robomimic normalise robot state.
//!
//! Why: raw, the inputs live on very different scales (end-effector height ~0.9–1.2 m, axis-angle
//! components near ±π, finger positions ±0.04 m), so the centimetres that decide a grasp are a
//! 1% ripple on a constant. Measured (docs/measured.md, T8): the scripted expert always closes at
//! z = 0.9149 ± 0.0011 m, yet a policy fed raw proprio closed 1.4–4 cm higher.
//!
//! The statistics travel with the checkpoint (`proprio_stats.json`, written by the trainer);
//! training and evaluation call the same [`ProprioStats::normalize`]. Pure functions, no tensors.

use crate::error::{ModelError, Result};
use crate::sequence::PROPRIO_DIM;
use serde::{Deserialize, Serialize};

/// Below this a dimension counts as constant and is only centred (divided by 1).
pub const MIN_STD: f32 = 1e-6;

/// Per-dimension mean and standard deviation of the training proprio vectors.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ProprioStats {
    pub mean: [f32; PROPRIO_DIM],
    pub std: [f32; PROPRIO_DIM],
}

impl ProprioStats {
    /// Mean and (population) standard deviation per dimension, accumulated in f64. Refuses an
    /// empty set and non-finite values, naming the row.
    pub fn from_rows(rows: &[[f32; PROPRIO_DIM]]) -> Result<Self> {
        if rows.is_empty() {
            return Err(ModelError::Config {
                field: "proprio",
                msg: "cannot compute statistics from zero rows".into(),
            });
        }
        if let Some(i) = rows.iter().position(|r| r.iter().any(|v| !v.is_finite())) {
            return Err(ModelError::Config { field: "proprio", msg: format!("row {i} is not finite: {:?}", rows[i]) });
        }
        let n = rows.len() as f64;
        let mut mean = [0f32; PROPRIO_DIM];
        let mut std = [0f32; PROPRIO_DIM];
        for d in 0..PROPRIO_DIM {
            let m = rows.iter().map(|r| f64::from(r[d])).sum::<f64>() / n;
            let var = rows.iter().map(|r| (f64::from(r[d]) - m).powi(2)).sum::<f64>() / n;
            mean[d] = m as f32;
            std[d] = var.sqrt() as f32;
        }
        Ok(Self { mean, std })
    }

    /// `(x - mean) / std` per dimension in place (a constant dimension is only centred).
    pub fn normalize(&self, p: &mut [f32; PROPRIO_DIM]) {
        for ((v, &m), &s) in p.iter_mut().zip(&self.mean).zip(&self.std) {
            *v = (*v - m) / if s < MIN_STD { 1.0 } else { s };
        }
    }

    /// [`ProprioStats::normalize`] of a copy.
    pub fn normalized(&self, mut p: [f32; PROPRIO_DIM]) -> [f32; PROPRIO_DIM] {
        self.normalize(&mut p);
        p
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn standardises_each_dimension_and_centres_constant_ones() {
        let rows = [[0.9, 0.0, 0.0, 3.1, 0.0, 0.0, 0.04, -0.04], [1.1, 0.0, 0.0, 3.1, 0.0, 0.0, 0.02, -0.02]];
        let s = ProprioStats::from_rows(&rows).unwrap();
        assert!((s.mean[0] - 1.0).abs() < 1e-6 && (s.std[0] - 0.1).abs() < 1e-6, "{s:?}");
        assert_eq!(s.std[3], 0.0);
        let a = s.normalized(rows[0]);
        let b = s.normalized(rows[1]);
        assert!((a[0] + 1.0).abs() < 1e-5 && (b[0] - 1.0).abs() < 1e-5, "{a:?} {b:?}");
        assert!((a[6] - 1.0).abs() < 1e-4 && (b[7] - 1.0).abs() < 1e-4, "{a:?} {b:?}");
        // The constant axis-angle component is only centred.
        assert_eq!((a[3], b[3]), (0.0, 0.0));
        // One centimetre of height is now a tenth of a unit, not a 1% ripple on 1.0.
        let mut up = rows[0];
        up[0] += 0.01;
        assert!((s.normalized(up)[0] - a[0] - 0.1).abs() < 1e-4);
    }

    #[test]
    fn bad_rows_are_refused() {
        assert!(ProprioStats::from_rows(&[]).is_err());
        let mut r = [[0.0f32; PROPRIO_DIM]; 3];
        r[2][5] = f32::NAN;
        let e = ProprioStats::from_rows(&r).unwrap_err().to_string();
        assert!(e.contains("row 2"), "{e}");
    }

    #[test]
    fn round_trips_through_json() {
        let s = ProprioStats { mean: [0.5; PROPRIO_DIM], std: [0.25; PROPRIO_DIM] };
        let back: ProprioStats = serde_json::from_str(&serde_json::to_string(&s).unwrap()).unwrap();
        assert_eq!(back, s);
    }
}
