//! Multi-head self-attention of one sequence on raw buffers, forward and backward, for the
//! training engine. Input: the sequence's rows of the fused projection `qkv` [T, 3D]; output the
//! merged heads [T, D]. The forward keeps the rotated q and k ([H, T, hd]) and the probabilities
//! ([H, T, T]) for the backward (cheap at these sizes: T <= ~200), so nothing is recomputed.
//! Same maths as `ops::attention` (RoPE half-split at positions 0..T, optional causal mask).

use super::gemm::{matmul, View};
use crate::ops::rope::RopeTable;
use crate::ops::softmax::{softmax_bwd_row, softmax_row};

/// Sizes of one attention call.
#[derive(Debug, Clone, Copy)]
pub(crate) struct AttnDims {
    pub t: usize,
    pub d: usize,
    pub heads: usize,
    pub causal: bool,
}

impl AttnDims {
    fn hd(&self) -> usize {
        self.d / self.heads
    }
}

/// Rows `0..t` of the head-`hi` columns of `part` (0 = q, 1 = k, 2 = v) of `qkv` -> `dst` [t, hd],
/// rotated when `rope` is given.
fn load_head(dst: &mut [f32], qkv: &[f32], dm: AttnDims, part: usize, hi: usize, rope: Option<&RopeTable>) {
    let (d, hd, t) = (dm.d, dm.hd(), dm.t);
    let src = &qkv[part * d + hi * hd..];
    match rope {
        Some(r) => r.rotate_rows(dst, src, 3 * d, t, false),
        None => {
            for ti in 0..t {
                dst[ti * hd..(ti + 1) * hd].copy_from_slice(&src[ti * 3 * d..][..hd]);
            }
        }
    }
}

/// Forward: fills `ctx` [t, d], and saves `qr`, `kr` [h, t, hd] and `p` [h, t, t].
pub(crate) fn attn_fwd(
    qkv: &[f32],
    ctx: &mut [f32],
    qr: &mut [f32],
    kr: &mut [f32],
    p: &mut [f32],
    dm: AttnDims,
    rope: Option<&RopeTable>,
) {
    let (t, d, hd) = (dm.t, dm.d, dm.hd());
    let scale = 1.0 / (hd as f32).sqrt();
    for hi in 0..dm.heads {
        let q = &mut qr[hi * t * hd..(hi + 1) * t * hd];
        let k = &mut kr[hi * t * hd..(hi + 1) * t * hd];
        let ph = &mut p[hi * t * t..(hi + 1) * t * t];
        load_head(q, qkv, dm, 0, hi, rope);
        load_head(k, qkv, dm, 1, hi, rope);
        matmul(ph, t, View::rows(q, t, hd, hd), View::transposed(k, t, hd, hd), false, scale);
        for (i, row) in ph.chunks_exact_mut(t).enumerate() {
            softmax_row(row, if dm.causal { i + 1 } else { t }, 1.0);
        }
        let v = View::rows(&qkv[2 * d + hi * hd..], t, hd, 3 * d);
        matmul(&mut ctx[hi * hd..], d, View::rows(ph, t, t, t), v, false, 1.0);
    }
}

/// Scratch of the backward pass, reused across calls.
#[derive(Default)]
pub(crate) struct AttnScratch {
    dp: Vec<f32>,
    ds: Vec<f32>,
    dq: Vec<f32>,
    dk: Vec<f32>,
}

/// What `attn_fwd` read and kept for the backward: the fused projection `qkv` [t, 3d], the
/// rotated `qr`, `kr` [h, t, hd] and the probabilities `p` [h, t, t].
#[derive(Clone, Copy)]
pub(crate) struct AttnSaved<'a> {
    pub qkv: &'a [f32],
    pub qr: &'a [f32],
    pub kr: &'a [f32],
    pub p: &'a [f32],
}

/// Backward: from `dctx` [t, d] and the saved activations, writes every element of `dqkv` [t, 3d].
pub(crate) fn attn_bwd(
    saved: AttnSaved,
    dctx: &[f32],
    dqkv: &mut [f32],
    sc: &mut AttnScratch,
    dm: AttnDims,
    rope: Option<&RopeTable>,
) {
    let AttnSaved { qkv, qr, kr, p } = saved;
    let (t, d, hd) = (dm.t, dm.d, dm.hd());
    let scale = 1.0 / (hd as f32).sqrt();
    for buf in [&mut sc.dp, &mut sc.ds] {
        buf.resize(t * t, 0.0);
    }
    for buf in [&mut sc.dq, &mut sc.dk] {
        buf.resize(t * hd, 0.0);
    }
    for hi in 0..dm.heads {
        let q = &qr[hi * t * hd..(hi + 1) * t * hd];
        let k = &kr[hi * t * hd..(hi + 1) * t * hd];
        let ph = &p[hi * t * t..(hi + 1) * t * t];
        let dout = View::rows(&dctx[hi * hd..], t, hd, d);
        // dV = P^T dO
        matmul(&mut dqkv[2 * d + hi * hd..], 3 * d, View::transposed(ph, t, t, t), dout, false, 1.0);
        // dP = dO V^T
        let v = View::transposed(&qkv[2 * d + hi * hd..], t, hd, 3 * d);
        matmul(&mut sc.dp[..t * t], t, dout, v, false, 1.0);
        for i in 0..t {
            let r = i * t..(i + 1) * t;
            softmax_bwd_row(&mut sc.ds[r.clone()], &ph[r.clone()], &sc.dp[r], scale);
        }
        // dQ = dS K, dK = dS^T Q (rotated frame)
        let ds = View::rows(&sc.ds[..t * t], t, t, t);
        matmul(&mut sc.dq[..t * hd], hd, ds, View::rows(k, t, hd, hd), false, 1.0);
        let dst = View::transposed(&sc.ds[..t * t], t, t, t);
        matmul(&mut sc.dk[..t * hd], hd, dst, View::rows(q, t, hd, hd), false, 1.0);
        for ti in 0..t {
            let (gq, gk) = (&sc.dq[ti * hd..(ti + 1) * hd], &sc.dk[ti * hd..(ti + 1) * hd]);
            let row = &mut dqkv[ti * 3 * d..(ti + 1) * 3 * d];
            match rope {
                Some(r) => {
                    r.rotate(&mut row[hi * hd..(hi + 1) * hd], gq, ti, true);
                    r.rotate(&mut row[d + hi * hd..d + (hi + 1) * hd], gk, ti, true);
                }
                None => {
                    row[hi * hd..(hi + 1) * hd].copy_from_slice(gq);
                    row[d + hi * hd..d + (hi + 1) * hd].copy_from_slice(gk);
                }
            }
        }
    }
}
