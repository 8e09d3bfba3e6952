//! Fused mean cross-entropy over logits `[N, C]` with integer targets, with backward
//! `(softmax - onehot) / N`. Used for the 7 action tokens per sample (C = 256 bins).

use super::simd::{exp_approx, max, sum};
use super::{slice_f32, with_f32};
use candle_core::{bail, CpuStorage, CustomOp1, Layout, Result, Shape, Tensor};
use std::sync::Arc;

struct CrossEntropyOp {
    targets: Arc<Vec<u32>>,
}

impl CustomOp1 for CrossEntropyOp {
    fn name(&self) -> &'static str {
        "cross-entropy"
    }

    fn cpu_fwd(&self, st: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let x = slice_f32(st, l, self.name())?;
        let (n, c) = l.shape().dims2()?;
        if self.targets.len() != n {
            bail!("cross-entropy: {} targets for {n} rows", self.targets.len());
        }
        let mut total = 0f64;
        for (row, &t) in x.chunks_exact(c).zip(self.targets.iter()) {
            let m = max(row);
            let lse = m + row.iter().map(|v| exp_approx(v - m)).sum::<f32>().ln();
            total += (lse - row[t as usize]) as f64;
        }
        Ok((CpuStorage::F32(vec![(total / n.max(1) as f64) as f32]), Shape::from(())))
    }

    fn bwd(&self, x: &Tensor, _loss: &Tensor, g: &Tensor) -> Result<Option<Tensor>> {
        let (n, c) = x.dims2()?;
        let g = g.to_dtype(candle_core::DType::F32)?.to_scalar::<f32>()? / n.max(1) as f32;
        let dx = with_f32(x, self.name(), |xs| {
            let mut dx = xs.to_vec();
            for (row, &t) in dx.chunks_exact_mut(c).zip(self.targets.iter()) {
                let m = max(row);
                row.iter_mut().for_each(|v| *v = exp_approx(*v - m));
                let inv = g / sum(row);
                row.iter_mut().for_each(|v| *v *= inv);
                row[t as usize] -= g;
            }
            Ok(dx)
        })?;
        Ok(Some(Tensor::from_vec(dx, (n, c), x.device())?))
    }
}

/// Mean cross-entropy of `logits` [N, C] against `targets` (N values in 0..C); a scalar.
pub fn cross_entropy(logits: &Tensor, targets: &[u32]) -> Result<Tensor> {
    let (n, c) = logits.dims2()?;
    if targets.len() != n {
        bail!("cross-entropy: {} targets for {n} rows", targets.len());
    }
    if let Some(t) = targets.iter().find(|&&t| t as usize >= c) {
        bail!("cross-entropy: target {t} out of range for {c} classes");
    }
    logits.contiguous()?.apply_op1(CrossEntropyOp { targets: Arc::new(targets.to_vec()) })
}

/// Fraction of rows whose argmax equals the target (first maximum wins).
pub fn accuracy(logits: &Tensor, targets: &[u32]) -> Result<f32> {
    let (n, c) = logits.dims2()?;
    with_f32(logits, "accuracy", |xs| {
        let hits = xs.chunks_exact(c).zip(targets).filter(|(row, &t)| argmax(row) == t as usize).count();
        Ok(hits as f32 / n.max(1) as f32)
    })
}

/// Index of the first maximum of a row.
pub fn argmax(row: &[f32]) -> usize {
    let mut best = 0;
    for (i, &v) in row.iter().enumerate() {
        if v > row[best] {
            best = i;
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ops::testutil::{check_grad_fd, max_abs_diff, randn};
    use candle_core::{Device, Var, D};

    #[test]
    fn matches_candle_nn_loss() {
        let dev = Device::Cpu;
        let x = Var::from_vec(randn(&[9, 33], 1, 5.0), (9, 33), &dev).unwrap();
        let targets: Vec<u32> = (0..9).map(|i| (i * 7 % 33) as u32).collect();
        let t = Tensor::new(targets.as_slice(), &dev).unwrap();
        let ours = cross_entropy(x.as_tensor(), &targets).unwrap();
        let lsm = candle_nn::ops::log_softmax(x.as_tensor(), D::Minus1).unwrap();
        let reference = candle_nn::loss::nll(&lsm, &t).unwrap();
        assert!(max_abs_diff(&ours, &reference) < 1e-5);
        let g1 = ours.backward().unwrap();
        let g2 = reference.backward().unwrap();
        let d = max_abs_diff(g1.get(x.as_tensor()).unwrap(), g2.get(x.as_tensor()).unwrap());
        assert!(d < 1e-6, "grad diff {d}");
    }

    #[test]
    fn grad_matches_finite_differences() {
        let targets = [2u32, 0, 4];
        check_grad_fd(&|x| cross_entropy(x, &targets), &[3, 5], 2, 1e-2, 1e-2);
    }

    #[test]
    fn accuracy_and_range_checks() {
        let dev = Device::Cpu;
        let x = Tensor::new(&[[0.0f32, 2.0, 1.0], [3.0, 0.0, 0.0]], &dev).unwrap();
        assert_eq!(accuracy(&x, &[1, 1]).unwrap(), 0.5);
        assert!(cross_entropy(&x, &[3, 0]).is_err());
        assert!(cross_entropy(&x, &[0]).is_err());
    }
}
