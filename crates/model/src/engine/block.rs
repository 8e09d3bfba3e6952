//! One pre-norm transformer block (`x + attn(norm(x))`, then `h + mlp(norm(h))`, optional dropout
//! on both branches) on raw row-major buffers, forward and backward, for the training engine.
//! The same maths as `block::Block` with `ops::attention` and `ops::silu::swiglu`; the forward
//! keeps what the backward needs in `BlockActs`, and the backward accumulates the parameter
//! gradients into the flat gradient vector at the offsets of `BlockP`.

use super::attention::{attn_bwd, attn_fwd, AttnDims, AttnSaved, AttnScratch};
use super::gemm::{linear_dw, linear_dx, linear_fwd};
use super::kernels::{add_assign, dropout_mask, mul_assign};
use super::mlp::{mlp_bwd, mlp_fwd, MlpActs};
use super::params::{BlockP, LinearP};
use crate::ops::rmsnorm::{norm_bwd_acc, norm_rows};
use crate::ops::rope::RopeTable;

/// A contiguous sequence of `len` rows starting at row `start`; its attention probabilities sit
/// at `p_off` of the probability buffer (`heads * len * len` floats).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Seq {
    pub start: usize,
    pub len: usize,
    pub p_off: usize,
}

/// A block's parameters: its offsets `bp` into the flat parameter vector `params`.
#[derive(Clone, Copy)]
pub(crate) struct Weights<'a> {
    pub bp: &'a BlockP,
    pub params: &'a [f32],
}

/// A full block's call: its weights, the sequences its attention runs within, and RoPE (the
/// LM's blocks; `None` in the ViT).
#[derive(Clone, Copy)]
pub(crate) struct BlockCall<'a> {
    pub wt: Weights<'a>,
    pub seqs: &'a [Seq],
    pub rope: Option<&'a RopeTable>,
}

/// Per-block dropout: probability and the seed of this block's masks.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Dropout {
    pub p: f32,
    pub seed: u64,
}

/// The first `n` elements of `v`, growing it if needed (contents are stale; callers overwrite).
pub(crate) fn buf(v: &mut Vec<f32>, n: usize) -> &mut [f32] {
    if v.len() < n {
        v.resize(n, 0.0);
    }
    &mut v[..n]
}

/// What the forward pass of one block keeps for its backward.
#[derive(Default)]
pub(crate) struct BlockActs {
    xn1: Vec<f32>,
    qkv: Vec<f32>,
    qr: Vec<f32>,
    kr: Vec<f32>,
    p: Vec<f32>,
    ctx: Vec<f32>,
    h: Vec<f32>,
    mask1: Vec<f32>,
    mlp: MlpActs,
}

/// Row buffers reused by the backward passes (contents are stale between uses).
#[derive(Default)]
pub(crate) struct RowScratch {
    pub tw: Vec<f32>,
    pub tw2: Vec<f32>,
    pub tf: Vec<f32>,
    pub twide: Vec<f32>,
}

/// Backward scratch shared by all blocks of a thread.
#[derive(Default)]
pub(crate) struct BlockScratch {
    rows: RowScratch,
    attn: AttnScratch,
}

pub(crate) fn weight(params: &[f32], l: LinearP) -> &[f32] {
    &params[l.w..l.w + l.out * l.inp]
}

pub(crate) fn weight_grad(grads: &mut [f32], l: LinearP) -> &mut [f32] {
    &mut grads[l.w..l.w + l.out * l.inp]
}

fn probs_len(seqs: &[Seq], heads: usize) -> usize {
    seqs.iter().map(|s| s.p_off + heads * s.len * s.len).max().unwrap_or(0)
}

/// `out` [R, w] = block(x [R, w]); attention runs within each of `seqs`.
pub(crate) fn block_fwd(c: BlockCall, x: &[f32], out: &mut [f32], a: &mut BlockActs, dropout: Option<Dropout>) {
    let BlockCall { wt, seqs, rope } = c;
    let Weights { bp, params } = wt;
    let w = bp.width;
    let r = x.len() / w;
    let xn1 = buf(&mut a.xn1, r * w);
    norm_rows(xn1, x, &params[bp.ln1..bp.ln1 + w], bp.eps);
    let qkv = buf(&mut a.qkv, r * 3 * w);
    linear_fwd(qkv, xn1, weight(params, bp.qkv), r, 3 * w, w);
    let (qr, kr, ctx) = (buf(&mut a.qr, r * w), buf(&mut a.kr, r * w), buf(&mut a.ctx, r * w));
    let p = buf(&mut a.p, probs_len(seqs, bp.heads));
    for s in seqs {
        let dm = AttnDims { t: s.len, d: w, heads: bp.heads, causal: bp.causal };
        let rows = s.start * w..(s.start + s.len) * w;
        attn_fwd(
            &qkv[s.start * 3 * w..(s.start + s.len) * 3 * w],
            &mut ctx[rows.clone()],
            &mut qr[rows.clone()],
            &mut kr[rows],
            &mut p[s.p_off..s.p_off + bp.heads * s.len * s.len],
            dm,
            rope,
        );
    }
    let h = buf(&mut a.h, r * w);
    linear_fwd(h, ctx, weight(params, bp.o), r, w, w);
    if let Some(d) = dropout {
        let m = buf(&mut a.mask1, r * w);
        dropout_mask(m, d.p, d.seed);
        mul_assign(h, m);
    }
    add_assign(h, x);
    mlp_fwd(wt, h, out, &mut a.mlp, dropout);
}

/// Backward of `block_fwd`: `g` holds dL/d(out) on entry and dL/d(x) on return; the parameter
/// gradients are added into `grads`.
pub(crate) fn block_bwd(
    c: BlockCall,
    grads: &mut [f32],
    x: &[f32],
    g: &mut [f32],
    a: &BlockActs,
    sc: &mut BlockScratch,
    dropout: bool,
) {
    let BlockCall { wt, seqs, rope } = c;
    let Weights { bp, params } = wt;
    let w = bp.width;
    let r = x.len() / w;
    let rw = r * w;
    // MLP branch: g becomes dL/dh.
    mlp_bwd(wt, grads, &a.h[..rw], g, &a.mlp, dropout, &mut sc.rows);
    // Attention branch: h = x + mask1 * o(attn(qkv(norm1(x)))).
    let tw = buf(&mut sc.rows.tw, rw);
    let da: &[f32] = if dropout {
        tw.copy_from_slice(g);
        mul_assign(tw, &a.mask1[..rw]);
        tw
    } else {
        g
    };
    let dctx = buf(&mut sc.rows.tw2, rw);
    linear_dx(dctx, da, weight(params, bp.o), r, w, w, false);
    linear_dw(weight_grad(grads, bp.o), da, &a.ctx[..rw], r, w, w);
    let dqkv = buf(&mut sc.rows.twide, 3 * rw);
    for s in seqs {
        let dm = AttnDims { t: s.len, d: w, heads: bp.heads, causal: bp.causal };
        let rows = s.start * w..(s.start + s.len) * w;
        let wide = s.start * 3 * w..(s.start + s.len) * 3 * w;
        let saved = AttnSaved {
            qkv: &a.qkv[wide.clone()],
            qr: &a.qr[rows.clone()],
            kr: &a.kr[rows.clone()],
            p: &a.p[s.p_off..s.p_off + bp.heads * s.len * s.len],
        };
        attn_bwd(saved, &dctx[rows], &mut dqkv[wide], &mut sc.attn, dm, rope);
    }
    let dxn1 = buf(&mut sc.rows.tw, rw);
    linear_dx(dxn1, dqkv, weight(params, bp.qkv), r, 3 * w, w, false);
    linear_dw(weight_grad(grads, bp.qkv), dqkv, &a.xn1[..rw], r, 3 * w, w);
    norm_bwd_acc(g, &mut grads[bp.ln1..bp.ln1 + w], x, dxn1, &params[bp.ln1..bp.ln1 + w], bp.eps);
}
