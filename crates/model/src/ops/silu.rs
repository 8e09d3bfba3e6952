//! SiLU (`x * sigmoid(x)`) and the fused SwiGLU gate (`silu(g) * u` over a `[.., 2F]` input whose
//! first half is the gate g and second half the up projection u), both with backward. SwiGLU is
//! the Llama/Qwen MLP nonlinearity; one fused `gate_up` matmul feeds it, so no split copies.

use super::simd::{sigmoid, simd_kernel};
use super::{rows_per_task, slice_f32, with_f32};
use candle_core::{bail, CpuStorage, CustomOp1, Layout, Result, Shape, Tensor};
use rayon::prelude::*;

const CHUNK: usize = 16_384;

simd_kernel! {
    pub(crate) fn silu_slice(y: &mut [f32], x: &[f32]) {
        for i in 0..y.len() {
            y[i] = x[i] * sigmoid(x[i]);
        }
    }
}

simd_kernel! {
    pub(crate) fn silu_bwd_slice(dx: &mut [f32], x: &[f32], dy: &[f32]) {
        for i in 0..dx.len() {
            let s = sigmoid(x[i]);
            dx[i] = dy[i] * s * (1.0 + x[i] * (1.0 - s));
        }
    }
}

simd_kernel! {
    /// Rows of [2F] -> rows of [F].
    pub(crate) fn swiglu_rows(y: &mut [f32], x: &[f32], f: usize) {
        for (yr, xr) in y.chunks_exact_mut(f).zip(x.chunks_exact(2 * f)) {
            let (g, u) = xr.split_at(f);
            for i in 0..f {
                yr[i] = g[i] * sigmoid(g[i]) * u[i];
            }
        }
    }
}

simd_kernel! {
    pub(crate) fn swiglu_bwd_rows(dx: &mut [f32], x: &[f32], dy: &[f32], f: usize) {
        for ((dxr, xr), dyr) in dx.chunks_exact_mut(2 * f).zip(x.chunks_exact(2 * f)).zip(dy.chunks_exact(f)) {
            let (g, u) = xr.split_at(f);
            let (dg, du) = dxr.split_at_mut(f);
            for i in 0..f {
                let s = sigmoid(g[i]);
                let silu = g[i] * s;
                du[i] = dyr[i] * silu;
                dg[i] = dyr[i] * u[i] * s * (1.0 + g[i] * (1.0 - s));
            }
        }
    }
}

struct SiluOp;

impl CustomOp1 for SiluOp {
    fn name(&self) -> &'static str {
        "silu"
    }

    fn cpu_fwd(&self, st: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let x = slice_f32(st, l, self.name())?;
        let mut y = vec![0f32; x.len()];
        y.par_chunks_mut(CHUNK).zip(x.par_chunks(CHUNK)).for_each(|(yc, xc)| silu_slice(yc, xc));
        Ok((CpuStorage::F32(y), l.shape().clone()))
    }

    fn bwd(&self, x: &Tensor, _y: &Tensor, dy: &Tensor) -> Result<Option<Tensor>> {
        let dx = with_f32(x, self.name(), |xs| {
            with_f32(dy, self.name(), |dys| {
                let mut dx = vec![0f32; xs.len()];
                dx.par_chunks_mut(CHUNK)
                    .zip(xs.par_chunks(CHUNK).zip(dys.par_chunks(CHUNK)))
                    .for_each(|(a, (b, c))| silu_bwd_slice(a, b, c));
                Ok(dx)
            })
        })?;
        Ok(Some(Tensor::from_vec(dx, x.shape(), x.device())?))
    }
}

struct SwiGluOp;

impl CustomOp1 for SwiGluOp {
    fn name(&self) -> &'static str {
        "swiglu"
    }

    fn cpu_fwd(&self, st: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let x = slice_f32(st, l, self.name())?;
        let dims = l.dims();
        let two_f = *dims.last().unwrap_or(&0);
        if two_f == 0 || !two_f.is_multiple_of(2) {
            bail!("swiglu: last dimension must be even and > 0, got {dims:?}");
        }
        let f = two_f / 2;
        let rows = x.len() / two_f;
        let mut y = vec![0f32; rows * f];
        let per = rows_per_task(rows, two_f);
        y.par_chunks_mut(per * f).zip(x.par_chunks(per * two_f)).for_each(|(yc, xc)| swiglu_rows(yc, xc, f));
        let mut out = dims.to_vec();
        *out.last_mut().unwrap_or(&mut 0) = f;
        Ok((CpuStorage::F32(y), Shape::from(out)))
    }

    fn bwd(&self, x: &Tensor, _y: &Tensor, dy: &Tensor) -> Result<Option<Tensor>> {
        let two_f = x.dim(candle_core::D::Minus1)?;
        let f = two_f / 2;
        let dx = with_f32(x, self.name(), |xs| {
            with_f32(dy, self.name(), |dys| {
                let rows = xs.len() / two_f;
                let mut dx = vec![0f32; xs.len()];
                let per = rows_per_task(rows, two_f);
                dx.par_chunks_mut(per * two_f)
                    .zip(xs.par_chunks(per * two_f).zip(dys.par_chunks(per * f)))
                    .for_each(|(a, (b, c))| swiglu_bwd_rows(a, b, c, f));
                Ok(dx)
            })
        })?;
        Ok(Some(Tensor::from_vec(dx, x.shape(), x.device())?))
    }
}

/// Elementwise SiLU.
pub fn silu(x: &Tensor) -> Result<Tensor> {
    x.contiguous()?.apply_op1(SiluOp)
}

/// `silu(x[.., :F]) * x[.., F:]` for `x` of shape [.., 2F]; returns [.., F].
pub fn swiglu(x: &Tensor) -> Result<Tensor> {
    x.contiguous()?.apply_op1(SwiGluOp)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ops::testutil::{check_grad_fd, max_abs_diff, randn};
    use candle_core::{Device, Var, D};

    #[test]
    fn silu_matches_composed_reference() {
        let dev = Device::Cpu;
        let x = Var::from_vec(randn(&[40_000], 1, 8.0), 40_000, &dev).unwrap();
        let r = Tensor::from_vec(randn(&[40_000], 2, 1.0), 40_000, &dev).unwrap();
        let ours = silu(x.as_tensor()).unwrap();
        let reference = (x.as_tensor() * candle_nn::ops::sigmoid(x.as_tensor()).unwrap()).unwrap();
        assert!(max_abs_diff(&ours, &reference) < 1e-5);
        let g1 = (ours * &r).unwrap().sum_all().unwrap().backward().unwrap();
        let g2 = (reference * &r).unwrap().sum_all().unwrap().backward().unwrap();
        let d = max_abs_diff(g1.get(x.as_tensor()).unwrap(), g2.get(x.as_tensor()).unwrap());
        assert!(d < 1e-5, "grad diff {d}");
    }

    #[test]
    fn swiglu_matches_composed_reference() {
        let dev = Device::Cpu;
        let x = Var::from_vec(randn(&[3, 11, 64], 3, 4.0), (3, 11, 64), &dev).unwrap();
        let r = Tensor::from_vec(randn(&[3, 11, 32], 4, 1.0), (3, 11, 32), &dev).unwrap();
        let ours = swiglu(x.as_tensor()).unwrap();
        assert_eq!(ours.dims(), &[3, 11, 32]);
        let g = x.as_tensor().narrow(D::Minus1, 0, 32).unwrap();
        let u = x.as_tensor().narrow(D::Minus1, 32, 32).unwrap();
        let reference = ((&g * candle_nn::ops::sigmoid(&g).unwrap()).unwrap() * u).unwrap();
        assert!(max_abs_diff(&ours, &reference) < 1e-5);
        let g1 = (ours * &r).unwrap().sum_all().unwrap().backward().unwrap();
        let g2 = (reference * &r).unwrap().sum_all().unwrap().backward().unwrap();
        let d = max_abs_diff(g1.get(x.as_tensor()).unwrap(), g2.get(x.as_tensor()).unwrap());
        assert!(d < 1e-5, "grad diff {d}");
    }

    #[test]
    fn grads_match_finite_differences() {
        check_grad_fd(&silu, &[4, 5], 5, 1e-2, 1e-2);
        check_grad_fd(&swiglu, &[3, 8], 6, 1e-2, 1e-2);
    }

    #[test]
    fn swiglu_rejects_odd_width() {
        let x = Tensor::zeros((2, 5), candle_core::DType::F32, &Device::Cpu).unwrap();
        assert!(swiglu(&x).is_err());
    }
}
