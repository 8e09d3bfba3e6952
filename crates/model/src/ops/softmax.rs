//! Softmax over the last dimension with an optional scale and causal mask, with backward.
//! `softmax(scale * x)`; with `causal`, row i of each trailing [T, S] matrix keeps columns
//! `0..=i + (S - T)` and is exactly 0 elsewhere (the usual decoder mask, also valid for a query
//! block at the end of a longer key sequence). Used by the composed attention path.

use super::simd::{dot, exp_approx, max, simd_kernel, sum};
use super::{rows_per_task, slice_f32, with_f32};
use candle_core::{bail, CpuStorage, CustomOp1, Layout, Result, Shape, Tensor};
use rayon::prelude::*;

#[derive(Clone, Copy)]
struct SoftmaxOp {
    scale: f32,
    causal: bool,
}

simd_kernel! {
    /// In-place softmax of one row over its first `valid` entries; the rest become 0.
    pub(crate) fn softmax_row(row: &mut [f32], valid: usize, scale: f32) {
        let (live, dead) = row.split_at_mut(valid);
        let m = max(live);
        for v in live.iter_mut() {
            *v = exp_approx((*v - m) * scale);
        }
        let inv = 1.0 / sum(live);
        for v in live.iter_mut() {
            *v *= inv;
        }
        dead.fill(0.0);
    }
}

simd_kernel! {
    /// dx = scale * y * (dy - sum(y * dy)) for one row.
    pub(crate) fn softmax_bwd_row(dx: &mut [f32], y: &[f32], dy: &[f32], scale: f32) {
        let c = dot(y, dy);
        for i in 0..dx.len() {
            dx[i] = scale * y[i] * (dy[i] - c);
        }
    }
}

impl SoftmaxOp {
    /// Number of kept columns of global row `r` (rows of all trailing matrices concatenated).
    fn valid(&self, r: usize, t: usize, s: usize) -> usize {
        if self.causal {
            (r % t + 1 + s - t).min(s)
        } else {
            s
        }
    }

    fn dims(&self, l: &Layout) -> Result<(usize, usize)> {
        let dims = l.dims();
        let s = *dims.last().unwrap_or(&1);
        let t = if dims.len() >= 2 { dims[dims.len() - 2] } else { 1 };
        if self.causal && s < t {
            bail!("softmax: causal mask needs keys >= queries, got {dims:?}");
        }
        Ok((t, s))
    }
}

impl CustomOp1 for SoftmaxOp {
    fn name(&self) -> &'static str {
        "softmax-last-dim"
    }

    fn cpu_fwd(&self, st: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let x = slice_f32(st, l, self.name())?;
        let (t, s) = self.dims(l)?;
        let mut y = x.to_vec();
        let per = rows_per_task(x.len() / s.max(1), s);
        y.par_chunks_mut(per * s).enumerate().for_each(|(ci, chunk)| {
            for (k, row) in chunk.chunks_exact_mut(s).enumerate() {
                softmax_row(row, self.valid(ci * per + k, t, s), self.scale);
            }
        });
        Ok((CpuStorage::F32(y), l.shape().clone()))
    }

    fn bwd(&self, _x: &Tensor, y: &Tensor, dy: &Tensor) -> Result<Option<Tensor>> {
        let s = y.dim(candle_core::D::Minus1)?;
        let dx = with_f32(y, self.name(), |ys| {
            with_f32(dy, self.name(), |dys| {
                let mut dx = vec![0f32; ys.len()];
                let chunk = rows_per_task(ys.len() / s.max(1), s) * s;
                dx.par_chunks_mut(chunk).zip(ys.par_chunks(chunk).zip(dys.par_chunks(chunk))).for_each(
                    |(dxc, (yc, dyc))| {
                        for ((a, b), c) in dxc.chunks_exact_mut(s).zip(yc.chunks_exact(s)).zip(dyc.chunks_exact(s)) {
                            softmax_bwd_row(a, b, c, self.scale);
                        }
                    },
                );
                Ok(dx)
            })
        })?;
        Ok(Some(Tensor::from_vec(dx, y.shape(), y.device())?))
    }
}

/// Softmax over the last dimension of `x`.
pub fn softmax_last_dim(x: &Tensor) -> Result<Tensor> {
    softmax_scaled(x, 1.0, false)
}

/// `softmax(scale * x)` over the last dimension, optionally causal-masked.
pub fn softmax_scaled(x: &Tensor, scale: f32, causal: bool) -> Result<Tensor> {
    if scale.is_nan() || scale <= 0.0 {
        bail!("softmax: scale must be > 0, got {scale}");
    }
    x.contiguous()?.apply_op1(SoftmaxOp { scale, causal })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ops::testutil::{check_grad_fd, max_abs_diff, randn};
    use candle_core::{Device, Var, D};

    #[test]
    fn matches_candle_softmax_forward_and_backward() {
        let dev = Device::Cpu;
        let x = Var::from_vec(randn(&[3, 5, 37], 1, 4.0), (3, 5, 37), &dev).unwrap();
        let r = Tensor::from_vec(randn(&[3, 5, 37], 2, 1.0), (3, 5, 37), &dev).unwrap();
        let ours = softmax_scaled(x.as_tensor(), 0.7, false).unwrap();
        let reference = candle_nn::ops::softmax(&(x.as_tensor() * 0.7).unwrap(), D::Minus1).unwrap();
        assert!(max_abs_diff(&ours, &reference) < 1e-6);
        let g1 = (ours * &r).unwrap().sum_all().unwrap().backward().unwrap();
        let g2 = (reference * &r).unwrap().sum_all().unwrap().backward().unwrap();
        let d = max_abs_diff(g1.get(x.as_tensor()).unwrap(), g2.get(x.as_tensor()).unwrap());
        assert!(d < 1e-5, "grad diff {d}");
    }

    #[test]
    fn causal_mask_matches_additive_mask_reference() {
        let dev = Device::Cpu;
        let (t, s) = (4, 6);
        let x = Tensor::from_vec(randn(&[2, t, s], 3, 3.0), (2, t, s), &dev).unwrap();
        let ours = softmax_scaled(&x, 1.0, true).unwrap();
        let mask: Vec<f32> =
            (0..t).flat_map(|i| (0..s).map(move |j| if j <= i + s - t { 0.0 } else { f32::NEG_INFINITY })).collect();
        let mask = Tensor::from_vec(mask, (t, s), &dev).unwrap();
        let reference = candle_nn::ops::softmax(&x.broadcast_add(&mask).unwrap(), D::Minus1).unwrap();
        assert!(max_abs_diff(&ours, &reference) < 1e-6);
        let v = ours.to_vec3::<f32>().unwrap();
        assert_eq!(v[1][0][3], 0.0);
        assert!((v[1][0].iter().sum::<f32>() - 1.0).abs() < 1e-6);
    }

    #[test]
    fn grad_matches_finite_differences() {
        check_grad_fd(&|x| softmax_scaled(x, 0.5, false), &[3, 9], 7, 1e-2, 1e-2);
        check_grad_fd(&|x| softmax_scaled(x, 1.3, true), &[2, 5, 5], 8, 1e-2, 1e-2);
    }

    #[test]
    fn softmax_last_dim_rows_sum_to_one() {
        let dev = Device::Cpu;
        let x = Tensor::from_vec(randn(&[7, 300], 11, 30.0), (7, 300), &dev).unwrap();
        let y = softmax_last_dim(&x).unwrap().sum(D::Minus1).unwrap().to_vec1::<f32>().unwrap();
        assert!(y.iter().all(|s| (s - 1.0).abs() < 1e-5));
    }
}
