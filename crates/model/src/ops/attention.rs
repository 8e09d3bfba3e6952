//! Fused multi-head self-attention as one differentiable op: `qkv` [B, T, 3D] (the output of one
//! fused projection) -> `softmax(q k^T / sqrt(hd) + mask) v` [B, T, D], heads merged. RoPE on q and
//! k (positions 0..T) and the causal mask are applied inside. Each (batch, head) pair is one rayon
//! task running small single-threaded gemm calls, so both cores work even though every matrix is
//! tiny (Candle's batched matmul runs its batch loop serially). The backward pass recomputes the
//! probabilities (FlashAttention-style) instead of storing them, and returns d(qkv) in one tensor.

use super::rope::RopeTable;
use super::softmax::{softmax_bwd_row, softmax_row};
use super::{slice_f32, with_f32, SyncPtr};
use candle_core::{bail, CpuStorage, CustomOp1, Layout, Result, Shape, Tensor};
use gemm::Parallelism;
use rayon::prelude::*;
use std::sync::Arc;

struct FusedAttention {
    heads: usize,
    causal: bool,
    rope: Option<Arc<RopeTable>>,
}

/// A source operand of [`mm`]: element (i, j) at `ptr + i * rs + j * cs`.
#[derive(Clone, Copy)]
struct Src {
    ptr: *const f32,
    rs: usize,
    cs: usize,
}

impl Src {
    /// Row-major rows `stride` floats apart.
    fn rows(ptr: *const f32, stride: usize) -> Self {
        Self { ptr, rs: stride, cs: 1 }
    }

    /// The transpose of row-major rows `stride` floats apart.
    fn transposed(ptr: *const f32, stride: usize) -> Self {
        Self { ptr, rs: 1, cs: stride }
    }
}

/// The destination of [`mm`]: row-major rows `rs` floats apart.
#[derive(Clone, Copy)]
struct Dst {
    ptr: *mut f32,
    rs: usize,
}

impl Dst {
    fn rows(ptr: *mut f32, rs: usize) -> Self {
        Self { ptr, rs }
    }
}

/// `dst[m x n] = beta * lhs[m x k] * rhs[k x n]`, single-threaded.
///
/// # Safety
/// All pointers must be valid for the given shapes and strides; `dst` must not alias the inputs.
unsafe fn mm(m: usize, n: usize, k: usize, dst: Dst, lhs: Src, rhs: Src, beta: f32) {
    gemm::gemm(
        m,
        n,
        k,
        dst.ptr,
        1,
        dst.rs as isize,
        false,
        lhs.ptr,
        lhs.cs as isize,
        lhs.rs as isize,
        rhs.ptr,
        rhs.cs as isize,
        rhs.rs as isize,
        0.0,
        beta,
        false,
        false,
        false,
        Parallelism::None,
    );
}

/// Per-task scratch buffers.
struct Scratch {
    q: Vec<f32>,
    k: Vec<f32>,
    p: Vec<f32>,
    dp: Vec<f32>,
    ds: Vec<f32>,
    dq: Vec<f32>,
    dk: Vec<f32>,
}

impl Scratch {
    fn new(t: usize, hd: usize, backward: bool) -> Self {
        let n = if backward { 1 } else { 0 };
        Self {
            q: vec![0.0; t * hd],
            k: vec![0.0; t * hd],
            p: vec![0.0; t * t],
            dp: vec![0.0; n * t * t],
            ds: vec![0.0; n * t * t],
            dq: vec![0.0; n * t * hd],
            dk: vec![0.0; n * t * hd],
        }
    }
}

struct Dims {
    b: usize,
    t: usize,
    d: usize,
    h: usize,
    hd: usize,
}

impl FusedAttention {
    fn dims(&self, shape: &Shape) -> Result<Dims> {
        let (b, t, c) = shape.dims3()?;
        if c % 3 != 0 || (c / 3) % self.heads != 0 {
            bail!("fused-attention: qkv width {c} is not 3 x heads ({}) x head_dim", self.heads);
        }
        if let Some(r) = &self.rope {
            if t > r.max_pos() {
                bail!("fused-attention: sequence length {t} exceeds the RoPE table ({})", r.max_pos());
            }
            if r.head_dim() != c / 3 / self.heads {
                bail!("fused-attention: RoPE head dim {} != {}", r.head_dim(), c / 3 / self.heads);
            }
        }
        let d = c / 3;
        Ok(Dims { b, t, d, h: self.heads, hd: d / self.heads })
    }

    /// Loads rotated q, k of one (batch, head) and fills `p` with the attention probabilities.
    fn probs(&self, qkv: &[f32], dm: &Dims, bi: usize, hi: usize, sc: &mut Scratch) {
        let Dims { t, d, hd, .. } = *dm;
        let q_src = &qkv[bi * t * 3 * d + hi * hd..];
        let k_src = &q_src[d..];
        match &self.rope {
            Some(r) => {
                r.rotate_rows(&mut sc.q, q_src, 3 * d, t, false);
                r.rotate_rows(&mut sc.k, k_src, 3 * d, t, false);
            }
            None => {
                for ti in 0..t {
                    sc.q[ti * hd..][..hd].copy_from_slice(&q_src[ti * 3 * d..][..hd]);
                    sc.k[ti * hd..][..hd].copy_from_slice(&k_src[ti * 3 * d..][..hd]);
                }
            }
        }
        let scale = 1.0 / (hd as f32).sqrt();
        // SAFETY: q, k are [t, hd], p is [t, t], all owned by this task.
        unsafe {
            mm(
                t,
                t,
                hd,
                Dst::rows(sc.p.as_mut_ptr(), t),
                Src::rows(sc.q.as_ptr(), hd),
                Src::transposed(sc.k.as_ptr(), hd),
                scale,
            )
        };
        for (i, row) in sc.p.chunks_exact_mut(t).enumerate() {
            softmax_row(row, if self.causal { i + 1 } else { t }, 1.0);
        }
    }
}

impl CustomOp1 for FusedAttention {
    fn name(&self) -> &'static str {
        "fused-attention"
    }

    fn cpu_fwd(&self, st: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let qkv = slice_f32(st, l, self.name())?;
        let dm = self.dims(l.shape())?;
        let Dims { b, t, d, h, hd } = dm;
        let mut out = vec![0f32; b * t * d];
        let optr = SyncPtr(out.as_mut_ptr());
        (0..b * h).into_par_iter().for_each_init(
            || Scratch::new(t, hd, false),
            |sc, bh| {
                let (bi, hi) = (bh / h, bh % h);
                self.probs(qkv, &dm, bi, hi, sc);
                // SAFETY: task (bi, hi) alone writes out[bi, :, hi*hd..(hi+1)*hd]; v is read-only.
                unsafe {
                    let v = qkv.as_ptr().add(bi * t * 3 * d + 2 * d + hi * hd);
                    let o = optr.get().add(bi * t * d + hi * hd);
                    mm(t, hd, t, Dst::rows(o, d), Src::rows(sc.p.as_ptr(), t), Src::rows(v, 3 * d), 1.0);
                }
            },
        );
        Ok((CpuStorage::F32(out), Shape::from((b, t, d))))
    }

    fn bwd(&self, qkv_t: &Tensor, _out: &Tensor, dout_t: &Tensor) -> Result<Option<Tensor>> {
        let dm = self.dims(qkv_t.shape())?;
        let Dims { b, t, d, h, hd } = dm;
        let dqkv = with_f32(qkv_t, self.name(), |qkv| {
            with_f32(dout_t, self.name(), |dout| {
                let mut dqkv = vec![0f32; b * t * 3 * d];
                let gptr = SyncPtr(dqkv.as_mut_ptr());
                (0..b * h).into_par_iter().for_each_init(
                    || Scratch::new(t, hd, true),
                    // SAFETY: every (batch, head) pair is one task, so each writes its own columns.
                    |sc, bh| unsafe { self.head_bwd(qkv, dout, &dm, (bh / h, bh % h), sc, gptr) },
                );
                Ok(dqkv)
            })
        })?;
        Ok(Some(Tensor::from_vec(dqkv, qkv_t.shape(), qkv_t.device())?))
    }
}

impl FusedAttention {
    /// The backward of one (batch `bi`, head `hi`): the probabilities recomputed, then dV, dP,
    /// dS (softmax backward), dQ and dK (rotated back through RoPE), written into the head's
    /// columns of `dqkv` ([B, T, 3D]).
    ///
    /// # Safety
    /// `gptr` points to dqkv's B x T x 3D floats, and no other thread reads or writes the head-`hi`
    /// columns of batch `bi` while this runs.
    unsafe fn head_bwd(
        &self,
        qkv: &[f32],
        dout: &[f32],
        dm: &Dims,
        (bi, hi): (usize, usize),
        sc: &mut Scratch,
        gptr: SyncPtr,
    ) {
        let Dims { t, d, hd, .. } = *dm;
        let scale = 1.0 / (hd as f32).sqrt();
        self.probs(qkv, dm, bi, hi, sc);
        // SAFETY: the caller's guarantee: this call alone writes the head-hi columns of
        // batch bi in the q, k and v parts of dqkv; the inputs are read-only.
        unsafe {
            let v = qkv.as_ptr().add(bi * t * 3 * d + 2 * d + hi * hd);
            let dov = dout.as_ptr().add(bi * t * d + hi * hd);
            let dv = gptr.get().add(bi * t * 3 * d + 2 * d + hi * hd);
            // dV = P^T dO
            mm(t, hd, t, Dst::rows(dv, 3 * d), Src::transposed(sc.p.as_ptr(), t), Src::rows(dov, d), 1.0);
            // dP = dO V^T
            mm(t, t, hd, Dst::rows(sc.dp.as_mut_ptr(), t), Src::rows(dov, d), Src::transposed(v, 3 * d), 1.0);
        }
        for i in 0..t {
            let r = i * t..(i + 1) * t;
            softmax_bwd_row(&mut sc.ds[r.clone()], &sc.p[r.clone()], &sc.dp[r], scale);
        }
        // SAFETY: scratch buffers of this task only.
        unsafe {
            // dQ = dS K, dK = dS^T Q (rotated frame)
            mm(
                t,
                hd,
                t,
                Dst::rows(sc.dq.as_mut_ptr(), hd),
                Src::rows(sc.ds.as_ptr(), t),
                Src::rows(sc.k.as_ptr(), hd),
                1.0,
            );
            mm(
                t,
                hd,
                t,
                Dst::rows(sc.dk.as_mut_ptr(), hd),
                Src::transposed(sc.ds.as_ptr(), t),
                Src::rows(sc.q.as_ptr(), hd),
                1.0,
            );
        }
        if let Some(r) = &self.rope {
            // Back from the rotated frame; q/k scratch is free to reuse now.
            r.rotate_rows(&mut sc.q, &sc.dq, hd, t, true);
            r.rotate_rows(&mut sc.k, &sc.dk, hd, t, true);
        } else {
            sc.q.copy_from_slice(&sc.dq);
            sc.k.copy_from_slice(&sc.dk);
        }
        for ti in 0..t {
            let base = (bi * t + ti) * 3 * d + hi * hd;
            // SAFETY: the head columns this call alone writes (see above).
            unsafe {
                std::ptr::copy_nonoverlapping(sc.q.as_ptr().add(ti * hd), gptr.get().add(base), hd);
                std::ptr::copy_nonoverlapping(sc.k.as_ptr().add(ti * hd), gptr.get().add(base + d), hd);
            }
        }
    }
}

/// Multi-head attention of `qkv` [B, T, 3D] -> [B, T, D]; RoPE at positions 0..T if `rope`.
pub fn fused_attention(qkv: &Tensor, heads: usize, causal: bool, rope: Option<&Arc<RopeTable>>) -> Result<Tensor> {
    if heads == 0 {
        bail!("fused-attention: heads must be > 0");
    }
    qkv.contiguous()?.apply_op1(FusedAttention { heads, causal, rope: rope.cloned() })
}

/// The same attention from composed ops (head split + RoPE op, matmuls, custom softmax).
pub fn composed_attention(qkv: &Tensor, heads: usize, causal: bool, rope: Option<&Arc<RopeTable>>) -> Result<Tensor> {
    use super::rope::split_heads;
    let (b, t, c) = qkv.dims3()?;
    let d = c / 3;
    let hd = d / heads;
    let q = split_heads(qkv, heads, d, 0, rope)?; // [B, H, T, hd]
    let k = split_heads(qkv, heads, d, d, rope)?;
    let v = split_heads(qkv, heads, d, 2 * d, None)?;
    let scores = q.matmul(&k.t()?)?; // [B, H, T, T]
    let p = super::softmax::softmax_scaled(&scores, 1.0 / (hd as f32).sqrt(), causal)?;
    let o = p.matmul(&v)?; // [B, H, T, hd]
    o.transpose(1, 2)?.reshape((b, t, d))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ops::testutil::{check_grad_fd, max_abs_diff, randn};
    use candle_core::{Device, Var};

    fn compare(b: usize, t: usize, heads: usize, hd: usize, causal: bool, rope: bool) {
        let dev = Device::Cpu;
        let d = heads * hd;
        let table = Arc::new(RopeTable::new(hd, 128, 10_000.0));
        let rope = rope.then_some(&table);
        let x = Var::from_vec(randn(&[b, t, 3 * d], 1, 1.5), (b, t, 3 * d), &dev).unwrap();
        let r = Tensor::from_vec(randn(&[b, t, d], 2, 1.0), (b, t, d), &dev).unwrap();
        let fused = fused_attention(x.as_tensor(), heads, causal, rope).unwrap();
        let composed = composed_attention(x.as_tensor(), heads, causal, rope).unwrap();
        assert!(max_abs_diff(&fused, &composed) < 1e-5);
        let g1 = (fused * &r).unwrap().sum_all().unwrap().backward().unwrap();
        let g2 = (composed * &r).unwrap().sum_all().unwrap().backward().unwrap();
        let diff = max_abs_diff(g1.get(x.as_tensor()).unwrap(), g2.get(x.as_tensor()).unwrap());
        assert!(diff < 1e-4, "grad diff {diff}");
    }

    #[test]
    fn fused_matches_composed_causal_rope() {
        compare(3, 23, 4, 8, true, true);
    }

    #[test]
    fn fused_matches_composed_bidirectional() {
        compare(2, 16, 2, 16, false, false);
    }

    #[test]
    fn causal_attention_ignores_the_future() {
        let dev = Device::Cpu;
        let table = Arc::new(RopeTable::new(4, 16, 10_000.0));
        let x = randn(&[1, 6, 24], 3, 1.0);
        let mut y = x.clone();
        for v in &mut y[5 * 24..] {
            *v += 3.0; // change only the last token
        }
        let a = fused_attention(&Tensor::from_vec(x, (1, 6, 24), &dev).unwrap(), 2, true, Some(&table)).unwrap();
        let b = fused_attention(&Tensor::from_vec(y, (1, 6, 24), &dev).unwrap(), 2, true, Some(&table)).unwrap();
        let d = max_abs_diff(&a.narrow(1, 0, 5).unwrap(), &b.narrow(1, 0, 5).unwrap());
        assert_eq!(d, 0.0);
    }

    #[test]
    fn grad_matches_finite_differences() {
        let table = Arc::new(RopeTable::new(4, 16, 10_000.0));
        check_grad_fd(&|x| fused_attention(x, 2, true, Some(&table)), &[2, 5, 24], 5, 1e-2, 2e-2);
        check_grad_fd(&|x| fused_attention(x, 1, false, None), &[1, 4, 12], 6, 1e-2, 2e-2);
    }
}
