//! RMSNorm over the last dimension, `y = x / sqrt(mean(x^2) + eps) * w`, with backward for x and w.
//! Used before every attention / MLP block and at the end of the ViT and the LM.

use super::simd::{dot, simd_kernel};
use super::{rows_per_task, slice_f32, with_f32};
use candle_core::{bail, CpuStorage, CustomOp2, Layout, Result, Shape, Tensor};
use rayon::prelude::*;

struct RmsNormOp {
    eps: f32,
}

simd_kernel! {
    pub(crate) fn norm_rows(y: &mut [f32], x: &[f32], w: &[f32], eps: f32) {
        let d = w.len();
        for (yr, xr) in y.chunks_exact_mut(d).zip(x.chunks_exact(d)) {
            let rstd = 1.0 / (dot(xr, xr) / d as f32 + eps).sqrt();
            for i in 0..d {
                yr[i] = xr[i] * rstd * w[i];
            }
        }
    }
}

simd_kernel! {
    /// RMSNorm backward over rows of width `w.len()`: `dx += d/dx`, `dw += d/dw`. The op's
    /// backward runs it into zeroed buffers; the training engine accumulates into the residual
    /// gradient it already holds.
    pub(crate) fn norm_bwd_acc(dx: &mut [f32], dw: &mut [f32], x: &[f32], dy: &[f32], w: &[f32], eps: f32) {
        let d = w.len();
        for ((dxr, xr), dyr) in dx.chunks_exact_mut(d).zip(x.chunks_exact(d)).zip(dy.chunks_exact(d)) {
            let rstd = 1.0 / (dot(xr, xr) / d as f32 + eps).sqrt();
            // c = mean(dy * w * xhat)
            let mut c = 0f32;
            for i in 0..d {
                let xhat = xr[i] * rstd;
                c += dyr[i] * w[i] * xhat;
                dw[i] += dyr[i] * xhat;
            }
            c /= d as f32;
            for i in 0..d {
                dxr[i] += rstd * (dyr[i] * w[i] - xr[i] * rstd * c);
            }
        }
    }
}

impl CustomOp2 for RmsNormOp {
    fn name(&self) -> &'static str {
        "rms-norm"
    }

    fn cpu_fwd(&self, s1: &CpuStorage, l1: &Layout, s2: &CpuStorage, l2: &Layout) -> Result<(CpuStorage, Shape)> {
        let x = slice_f32(s1, l1, self.name())?;
        let w = slice_f32(s2, l2, self.name())?;
        let d = w.len();
        if l1.dims().last() != Some(&d) {
            bail!("rms-norm: input {:?} does not end in the weight size {d}", l1.dims());
        }
        let mut y = vec![0f32; x.len()];
        let chunk = rows_per_task(x.len() / d, d) * d;
        y.par_chunks_mut(chunk).zip(x.par_chunks(chunk)).for_each(|(yc, xc)| norm_rows(yc, xc, w, self.eps));
        Ok((CpuStorage::F32(y), l1.shape().clone()))
    }

    fn bwd(&self, x: &Tensor, w: &Tensor, _res: &Tensor, dy: &Tensor) -> Result<(Option<Tensor>, Option<Tensor>)> {
        let eps = self.eps;
        let (dx, dw) = with_f32(x, self.name(), |xs| {
            with_f32(w, self.name(), |ws| {
                with_f32(dy, self.name(), |dys| {
                    let d = ws.len();
                    let mut dx = vec![0f32; xs.len()];
                    let chunk = rows_per_task(xs.len() / d, d) * d;
                    let dw = dx
                        .par_chunks_mut(chunk)
                        .zip(xs.par_chunks(chunk))
                        .zip(dys.par_chunks(chunk))
                        .map(|((dxc, xc), dyc)| {
                            let mut dw = vec![0f32; d];
                            norm_bwd_acc(dxc, &mut dw, xc, dyc, ws, eps);
                            dw
                        })
                        .reduce(
                            || vec![0f32; d],
                            |mut a, b| {
                                a.iter_mut().zip(&b).for_each(|(a, b)| *a += b);
                                a
                            },
                        );
                    Ok((dx, dw))
                })
            })
        })?;
        let dx = Tensor::from_vec(dx, x.shape(), x.device())?;
        let dw = Tensor::from_vec(dw, w.shape(), w.device())?;
        Ok((Some(dx), Some(dw)))
    }
}

/// RMSNorm of `x` `[.., D]` with weight `w` `[D]`.
pub fn rms_norm(x: &Tensor, w: &Tensor, eps: f32) -> Result<Tensor> {
    x.contiguous()?.apply_op2(&w.contiguous()?, RmsNormOp { eps })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ops::testutil::{check_grad_fd, max_abs_diff, randn};
    use candle_core::{Device, Var};

    #[test]
    fn matches_composed_candle_forward_and_backward() {
        let dev = Device::Cpu;
        let x = Var::from_vec(randn(&[5, 7, 48], 1, 2.0), (5, 7, 48), &dev).unwrap();
        let w = Var::from_vec(randn(&[48], 2, 1.0), 48, &dev).unwrap();
        let r = Tensor::from_vec(randn(&[5, 7, 48], 3, 1.0), (5, 7, 48), &dev).unwrap();
        let ours = rms_norm(x.as_tensor(), w.as_tensor(), 1e-5).unwrap();
        let reference = candle_nn::ops::rms_norm_slow(x.as_tensor(), w.as_tensor(), 1e-5).unwrap();
        assert!(max_abs_diff(&ours, &reference) < 1e-5);
        let g1 = (ours * &r).unwrap().sum_all().unwrap().backward().unwrap();
        let g2 = (reference * &r).unwrap().sum_all().unwrap().backward().unwrap();
        for v in [&x, &w] {
            let d = max_abs_diff(g1.get(v.as_tensor()).unwrap(), g2.get(v.as_tensor()).unwrap());
            assert!(d < 1e-4, "grad diff {d}");
        }
    }

    #[test]
    fn input_grad_matches_finite_differences() {
        let dev = Device::Cpu;
        let w = Tensor::from_vec(randn(&[6], 9, 1.0), 6, &dev).unwrap();
        check_grad_fd(&|x| rms_norm(x, &w, 1e-5), &[3, 6], 4, 1e-2, 2e-2);
    }

    #[test]
    fn weight_grad_matches_finite_differences() {
        let dev = Device::Cpu;
        let x = Tensor::from_vec(randn(&[4, 6], 5, 1.0), (4, 6), &dev).unwrap();
        check_grad_fd(&|w| rms_norm(&x, w, 1e-5), &[6], 6, 1e-2, 2e-2);
    }

    #[test]
    fn rejects_mismatched_weight() {
        let dev = Device::Cpu;
        let x = Tensor::zeros((2, 5), candle_core::DType::F32, &dev).unwrap();
        let w = Tensor::ones(4, candle_core::DType::F32, &dev).unwrap();
        assert!(rms_norm(&x, &w, 1e-5).is_err());
    }

    #[test]
    fn rms_backward_accumulates() {
        let x = [1.0f32, -2.0, 0.5, 3.0];
        let w = [0.5f32, 2.0];
        let dy = [1.0f32, 0.0, -1.0, 2.0];
        let (mut a, mut b) = (vec![0f32; 4], vec![1f32; 4]);
        let (mut ga, mut gb) = (vec![0f32; 2], vec![0f32; 2]);
        norm_bwd_acc(&mut a, &mut ga, &x, &dy, &w, 1e-5);
        norm_bwd_acc(&mut b, &mut gb, &x, &dy, &w, 1e-5);
        assert!(a.iter().zip(&b).all(|(p, q)| (p + 1.0 - q).abs() < 1e-6));
        assert_eq!(ga, gb);
    }
}
