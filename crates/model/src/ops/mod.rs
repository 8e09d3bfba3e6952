//! Custom Candle ops with forward AND backward passes. Candle-nn 0.11's fused softmax, norms and
//! rotary embedding are registered without a backward (`apply_op*_no_bwd`), so gradients stop at
//! them; these replacements are differentiable, contiguous-f32 CPU kernels parallelised over rows
//! with rayon, each checked against finite differences and composed Candle ops in its tests.

pub mod attention;
pub mod cross_entropy;
pub mod rmsnorm;
pub mod rope;
pub mod silu;
pub(crate) mod simd;
pub mod softmax;

use candle_core::{bail, CpuStorage, Layout, Result, Storage, Tensor};

/// The contiguous f32 data of a CPU storage under `layout`.
pub(crate) fn slice_f32<'a>(s: &'a CpuStorage, l: &Layout, op: &str) -> Result<&'a [f32]> {
    let data = match s {
        CpuStorage::F32(v) => v.as_slice(),
        _ => bail!("{op}: expected an f32 tensor"),
    };
    match l.contiguous_offsets() {
        Some((a, b)) => Ok(&data[a..b]),
        None => bail!("{op}: input must be contiguous (layout {l:?})"),
    }
}

/// Runs `f` on the contiguous f32 data of a CPU tensor (made contiguous if needed).
pub(crate) fn with_f32<R>(t: &Tensor, op: &str, f: impl FnOnce(&[f32]) -> Result<R>) -> Result<R> {
    let t = t.contiguous()?;
    let (st, l) = t.storage_and_layout();
    match &*st {
        Storage::Cpu(cpu) => f(slice_f32(cpu, l, op)?),
        _ => bail!("{op}: only the CPU device is supported"),
    }
}

/// Rows per rayon task: about 16k floats of work each, at least one row.
pub(crate) fn rows_per_task(rows: usize, row_len: usize) -> usize {
    let target = (16_384 / row_len.max(1)).max(1);
    let min_tasks = rayon::current_num_threads().max(1) * 4;
    target.min(rows.div_ceil(min_tasks)).max(1)
}

/// A raw pointer that parallel tasks use to write disjoint regions of one buffer.
#[derive(Clone, Copy)]
pub(crate) struct SyncPtr(pub *mut f32);
// SAFETY: only used for writes to disjoint regions, one task per region.
unsafe impl Send for SyncPtr {}
unsafe impl Sync for SyncPtr {}

impl SyncPtr {
    /// The pointer (a method, so closures capture the whole `Send` wrapper, not the field).
    pub(crate) fn get(self) -> *mut f32 {
        self.0
    }
}

#[cfg(test)]
pub(crate) mod testutil {
    use candle_core::{Device, Result, Tensor, Var};
    use rand::{Rng, SeedableRng};

    pub fn randn(shape: &[usize], seed: u64, scale: f32) -> Vec<f32> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let n: usize = shape.iter().product();
        (0..n).map(|_| (rng.random::<f32>() * 2.0 - 1.0) * scale).collect()
    }

    pub fn max_abs_diff(a: &Tensor, b: &Tensor) -> f32 {
        let a = a.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        let b = b.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        assert_eq!(a.len(), b.len());
        a.iter().zip(&b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
    }

    /// Compares d/dx sum(f(x) * r) from backprop with central finite differences.
    pub fn check_grad_fd(f: &dyn Fn(&Tensor) -> Result<Tensor>, shape: &[usize], seed: u64, eps: f32, tol: f32) {
        let dev = Device::Cpu;
        let x0 = randn(shape, seed, 1.0);
        let x = Var::from_vec(x0.clone(), shape, &dev).unwrap();
        let y = f(x.as_tensor()).unwrap();
        let r = Tensor::from_vec(randn(y.dims(), seed + 1, 1.0), y.dims(), &dev).unwrap();
        let loss = (y * &r).unwrap().sum_all().unwrap();
        let grads = loss.backward().unwrap();
        let g = grads.get(x.as_tensor()).expect("no gradient").flatten_all().unwrap();
        let g = g.to_vec1::<f32>().unwrap();
        let eval = |v: Vec<f32>| -> f32 {
            let t = Tensor::from_vec(v, shape, &dev).unwrap();
            (f(&t).unwrap() * &r).unwrap().sum_all().unwrap().to_scalar::<f32>().unwrap()
        };
        let scale = g.iter().fold(1.0f32, |m, v| m.max(v.abs()));
        for i in 0..x0.len() {
            let mut p = x0.clone();
            p[i] += eps;
            let mut m = x0.clone();
            m[i] -= eps;
            let fd = (eval(p) - eval(m)) / (2.0 * eps);
            assert!((fd - g[i]).abs() <= tol * scale, "element {i}: finite difference {fd} vs backprop {}", g[i]);
        }
    }
}
