//! The MLP sublayer of a block with its residual, `out = h + dropout(down(swiglu(gu(norm2(h)))))`,
//! forward and backward on raw row-major buffers. Shared by the full block (`block`, every row)
//! and the last block's tail (`tail`, only the action rows), which differ only in their
//! attention sublayer.

use super::block::{buf, weight, weight_grad, Dropout, RowScratch, Weights};
use super::gemm::{linear_dw, linear_dx, linear_fwd};
use super::kernels::{add_assign, dropout_mask, mul_assign};
use crate::ops::rmsnorm::{norm_bwd_acc, norm_rows};
use crate::ops::silu::{swiglu_bwd_rows, swiglu_rows};

/// Seed offset of the MLP branch's dropout mask (the attention branch uses the block's seed).
const MASK2_SEED: u64 = 0x9E37_79B9_7F4A_7C15;

/// What the MLP forward keeps for its backward.
#[derive(Default)]
pub(crate) struct MlpActs {
    xn2: Vec<f32>,
    gu: Vec<f32>,
    s: Vec<f32>,
    mask2: Vec<f32>,
}

/// `out` [r, w] = h + dropout(down(swiglu(gu(norm2(h))))) for `h` [r, w].
pub(crate) fn mlp_fwd(wt: Weights, h: &[f32], out: &mut [f32], a: &mut MlpActs, dropout: Option<Dropout>) {
    let Weights { bp, params } = wt;
    let (w, f) = (bp.width, bp.hidden);
    let r = h.len() / w;
    let xn2 = buf(&mut a.xn2, r * w);
    norm_rows(xn2, h, &params[bp.ln2..bp.ln2 + w], bp.eps);
    let gu = buf(&mut a.gu, r * 2 * f);
    linear_fwd(gu, xn2, weight(params, bp.gu), r, 2 * f, w);
    let s = buf(&mut a.s, r * f);
    swiglu_rows(s, gu, f);
    linear_fwd(out, s, weight(params, bp.down), r, w, f);
    if let Some(d) = dropout {
        let m = buf(&mut a.mask2, r * w);
        dropout_mask(m, d.p, d.seed ^ MASK2_SEED);
        mul_assign(out, m);
    }
    add_assign(out, h);
}

/// Backward of `mlp_fwd` for `h` [r, w]: `g` holds dL/d(out) on entry and dL/d(h) on return; the
/// parameter gradients are added into `grads`.
pub(crate) fn mlp_bwd(
    wt: Weights,
    grads: &mut [f32],
    h: &[f32],
    g: &mut [f32],
    a: &MlpActs,
    dropout: bool,
    sc: &mut RowScratch,
) {
    let Weights { bp, params } = wt;
    let (w, f) = (bp.width, bp.hidden);
    let r = h.len() / w;
    let (rw, rf) = (r * w, r * f);
    let tw = buf(&mut sc.tw, rw);
    let dm: &[f32] = if dropout {
        tw.copy_from_slice(g);
        mul_assign(tw, &a.mask2[..rw]);
        tw
    } else {
        g
    };
    let tf = buf(&mut sc.tf, rf);
    linear_dx(tf, dm, weight(params, bp.down), r, w, f, false);
    linear_dw(weight_grad(grads, bp.down), dm, &a.s[..rf], r, w, f);
    let dgu = buf(&mut sc.twide, 2 * rf);
    swiglu_bwd_rows(dgu, &a.gu[..2 * rf], tf, f);
    let dxn2 = buf(&mut sc.tw2, rw);
    linear_dx(dxn2, dgu, weight(params, bp.gu), r, 2 * f, w, false);
    linear_dw(weight_grad(grads, bp.gu), dgu, &a.xn2[..rw], r, 2 * f, w);
    norm_bwd_acc(g, &mut grads[bp.ln2..bp.ln2 + w], h, dxn2, &params[bp.ln2..bp.ln2 + w], bp.eps);
}
