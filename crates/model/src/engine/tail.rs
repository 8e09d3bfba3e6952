//! The last LM block, computed only where the loss reads it. The loss uses the hidden states of
//! the S action rows (S = chunk x 7), which are the last S rows of every packed sequence
//! (`sequence.rs`); so in the last block keys and values are needed at every row but queries,
//! the output projection, the residual and the MLP only at those S rows (a tail query block
//! attending causally to the whole sequence). Same function as `block::block_fwd` followed by
//! picking the rows, at ~1/5 of its cost for single-step ~90-token sequences and about 1/3 for
//! the 8-action chunks of `libero128` (56 of ~200 rows).

use super::block::{buf, weight, weight_grad, Dropout, RowScratch, Seq, Weights};
use super::gemm::{linear_dw, linear_dx, linear_fwd, matmul, View};
use super::kernels::{add_assign, dropout_mask, mul_assign};
use super::mlp::{mlp_bwd, mlp_fwd, MlpActs};
use crate::ops::rmsnorm::{norm_bwd_acc, norm_rows};
use crate::ops::rope::RopeTable;
use crate::ops::softmax::{softmax_bwd_row, softmax_row};

/// The tail's call: the last block's weights, the packed sequences, the `nq` action rows at the
/// end of each, and RoPE.
#[derive(Clone, Copy)]
pub(crate) struct TailCall<'a> {
    pub wt: Weights<'a>,
    pub seqs: &'a [Seq],
    pub nq: usize,
    pub rope: &'a RopeTable,
}

/// What the tail forward keeps for its backward.
#[derive(Default)]
pub(crate) struct TailActs {
    xn1: Vec<f32>,
    xq: Vec<f32>,
    kv: Vec<f32>,
    q: Vec<f32>,
    qr: Vec<f32>,
    kr: Vec<f32>,
    p: Vec<f32>,
    ctx: Vec<f32>,
    h: Vec<f32>,
    mask1: Vec<f32>,
    mlp: MlpActs,
    // backward scratch
    rows: RowScratch,
    dkv: Vec<f32>,
    dq: Vec<f32>,
    dp: Vec<f32>,
    dqh: Vec<f32>,
    dkh: Vec<f32>,
}

/// Offsets of the tail rows: for sequence j, rows `start + len - nq ..` of `x`.
fn tail_rows(seqs: &[Seq], nq: usize) -> impl Iterator<Item = (usize, usize)> + '_ {
    seqs.iter().enumerate().map(move |(j, s)| (j, s.start + s.len - nq))
}

/// `out` [n * nq, w] = rows `len - nq..len` of every sequence of `block(x)`; `x` is [R, w].
pub(crate) fn tail_fwd(c: TailCall, x: &[f32], out: &mut [f32], a: &mut TailActs, dropout: Option<Dropout>) {
    let TailCall { wt, seqs, nq, rope } = c;
    let Weights { bp, params } = wt;
    let (w, heads) = (bp.width, bp.heads);
    let hd = w / heads;
    let r = x.len() / w;
    let rq = seqs.len() * nq;
    let wqkv = weight(params, bp.qkv);
    let xn1 = buf(&mut a.xn1, r * w);
    norm_rows(xn1, x, &params[bp.ln1..bp.ln1 + w], bp.eps);
    let kv = buf(&mut a.kv, r * 2 * w);
    linear_fwd(kv, xn1, &wqkv[w * w..], r, 2 * w, w);
    let xq = buf(&mut a.xq, rq * w);
    for (j, row) in tail_rows(seqs, nq) {
        xq[j * nq * w..(j + 1) * nq * w].copy_from_slice(&xn1[row * w..(row + nq) * w]);
    }
    let q = buf(&mut a.q, rq * w);
    linear_fwd(q, xq, &wqkv[..w * w], rq, w, w);
    let (qr, kr, ctx) = (buf(&mut a.qr, rq * w), buf(&mut a.kr, r * w), buf(&mut a.ctx, rq * w));
    let plen: usize = seqs.iter().map(|s| heads * nq * s.len).sum();
    let p = buf(&mut a.p, plen);
    let scale = 1.0 / (hd as f32).sqrt();
    let mut p_off = 0;
    for (j, s) in seqs.iter().enumerate() {
        let t = s.len;
        for hi in 0..heads {
            let qh = &mut qr[(j * heads + hi) * nq * hd..][..nq * hd];
            for k in 0..nq {
                let src = &q[(j * nq + k) * w + hi * hd..][..hd];
                rope.rotate(&mut qh[k * hd..(k + 1) * hd], src, t - nq + k, false);
            }
            let kh = &mut kr[(s.start * heads + hi * t) * hd..][..t * hd];
            rope.rotate_rows(kh, &kv[s.start * 2 * w + hi * hd..], 2 * w, t, false);
            let ph = &mut p[p_off..p_off + nq * t];
            matmul(ph, t, View::rows(qh, nq, hd, hd), View::transposed(kh, t, hd, hd), false, scale);
            for (k, row) in ph.chunks_exact_mut(t).enumerate() {
                softmax_row(row, t - nq + k + 1, 1.0);
            }
            let v = View::rows(&kv[s.start * 2 * w + w + hi * hd..], t, hd, 2 * w);
            matmul(&mut ctx[j * nq * w + hi * hd..], w, View::rows(ph, nq, t, t), v, false, 1.0);
            p_off += nq * t;
        }
    }
    let h = buf(&mut a.h, rq * w);
    linear_fwd(h, ctx, weight(params, bp.o), rq, w, w);
    if let Some(d) = dropout {
        let m = buf(&mut a.mask1, rq * w);
        dropout_mask(m, d.p, d.seed);
        mul_assign(h, m);
    }
    for (j, row) in tail_rows(seqs, nq) {
        add_assign(&mut h[j * nq * w..(j + 1) * nq * w], &x[row * w..(row + nq) * w]);
    }
    mlp_fwd(wt, h, out, &mut a.mlp, dropout);
}

/// Backward of `tail_fwd`: from `g` = dL/d(out) [n * nq, w], writes dL/dx [R, w] into `gx` and
/// adds the parameter gradients into `grads`. `g` is used as scratch.
pub(crate) fn tail_bwd(
    c: TailCall,
    grads: &mut [f32],
    x: &[f32],
    g: &mut [f32],
    gx: &mut [f32],
    a: &mut TailActs,
    dropout: bool,
) {
    let TailCall { wt, seqs, nq, rope } = c;
    let Weights { bp, params } = wt;
    let (w, heads) = (bp.width, bp.heads);
    let hd = w / heads;
    let r = x.len() / w;
    let rq = seqs.len() * nq;
    let rqw = rq * w;
    // MLP branch on the tail rows.
    mlp_bwd(wt, grads, &a.h[..rqw], g, &a.mlp, dropout, &mut a.rows);
    // g = dL/dh now: the residual into x's tail rows, and the attention branch.
    gx.fill(0.0);
    for (j, row) in tail_rows(seqs, nq) {
        gx[row * w..(row + nq) * w].copy_from_slice(&g[j * nq * w..(j + 1) * nq * w]);
    }
    if dropout {
        mul_assign(g, &a.mask1[..rqw]);
    }
    let dctx = buf(&mut a.rows.tw, rqw);
    linear_dx(dctx, g, weight(params, bp.o), rq, w, w, false);
    linear_dw(weight_grad(grads, bp.o), g, &a.ctx[..rqw], rq, w, w);
    let dkv = buf(&mut a.dkv, r * 2 * w);
    let dq = buf(&mut a.dq, rqw);
    let scale = 1.0 / (hd as f32).sqrt();
    let mut p_off = 0;
    for (j, s) in seqs.iter().enumerate() {
        let t = s.len;
        let (dp, dqh, dkh) = (buf(&mut a.dp, 2 * nq * t), buf(&mut a.dqh, nq * hd), buf(&mut a.dkh, t * hd));
        let (dp, ds) = dp.split_at_mut(nq * t);
        for hi in 0..heads {
            let qh = &a.qr[(j * heads + hi) * nq * hd..][..nq * hd];
            let kh = &a.kr[(s.start * heads + hi * t) * hd..][..t * hd];
            let ph = &a.p[p_off..p_off + nq * t];
            let dout = View::rows(&dctx[j * nq * w + hi * hd..], nq, hd, w);
            let dv = &mut dkv[s.start * 2 * w + w + hi * hd..];
            matmul(dv, 2 * w, View::transposed(ph, nq, t, t), dout, false, 1.0);
            let v = View::transposed(&a.kv[s.start * 2 * w + w + hi * hd..], t, hd, 2 * w);
            matmul(dp, t, dout, v, false, 1.0);
            for k in 0..nq {
                let rr = k * t..(k + 1) * t;
                softmax_bwd_row(&mut ds[rr.clone()], &ph[rr.clone()], &dp[rr], scale);
            }
            matmul(dqh, hd, View::rows(ds, nq, t, t), View::rows(kh, t, hd, hd), false, 1.0);
            matmul(dkh, hd, View::transposed(ds, nq, t, t), View::rows(qh, nq, hd, hd), false, 1.0);
            for k in 0..nq {
                let dst = &mut dq[(j * nq + k) * w + hi * hd..][..hd];
                rope.rotate(dst, &dqh[k * hd..(k + 1) * hd], t - nq + k, true);
            }
            for ti in 0..t {
                let dst = &mut dkv[(s.start + ti) * 2 * w + hi * hd..][..hd];
                rope.rotate(dst, &dkh[ti * hd..(ti + 1) * hd], ti, true);
            }
            p_off += nq * t;
        }
    }
    let wqkv = weight(params, bp.qkv);
    let dxn1 = buf(&mut a.rows.twide, r * w);
    linear_dx(dxn1, dkv, &wqkv[w * w..], r, 2 * w, w, false);
    linear_dw(&mut grads[bp.qkv.w + w * w..bp.qkv.w + 3 * w * w], dkv, &a.xn1[..r * w], r, 2 * w, w);
    let dxq = buf(&mut a.rows.tw2, rqw);
    linear_dx(dxq, dq, &wqkv[..w * w], rq, w, w, false);
    linear_dw(&mut grads[bp.qkv.w..bp.qkv.w + w * w], dq, &a.xq[..rqw], rq, w, w);
    for (j, row) in tail_rows(seqs, nq) {
        add_assign(&mut dxn1[row * w..(row + nq) * w], &dxq[j * nq * w..(j + 1) * nq * w]);
    }
    norm_bwd_acc(gx, &mut grads[bp.ln1..bp.ln1 + w], x, dxn1, &params[bp.ln1..bp.ln1 + w], bp.eps);
}
