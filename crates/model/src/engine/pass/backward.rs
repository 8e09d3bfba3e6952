//! The backward stages of a pass, in reverse order of `forward.rs`, from dL/dlogits
//! (`ws.dlogits`, written with the loss) to the patch embedding. Each stage adds its parameter
//! gradients into the thread's flat gradient vector and leaves the gradient of its input in a
//! [`Workspace`] buffer for the next: `ws.g` (LM rows), `ws.t1` (projector output, then the
//! vision features), `ws.gv` (vision rows). `t1`..`t3` are scratch reused from stage to stage.

use super::{lin, Pass, Workspace};
use crate::engine::block::{block_bwd, buf, BlockCall, Weights};
use crate::engine::gemm::{linear_dw, linear_dx};
use crate::engine::kernels::{add_assign, col_sums_acc, mul_assign};
use crate::engine::tail::{tail_bwd, TailCall};
use crate::ops::rmsnorm::norm_bwd_acc;
use crate::ops::silu::silu_bwd_slice;
use crate::sequence::{N_BINS, PROPRIO_DIM};

/// Head and final norm: dL/d(action rows) of the last block in `ws.t2` [n7, d].
pub(super) fn head(p: &Pass, ws: &mut Workspace, grads: &mut [f32]) {
    let (lay, params, d, n7) = (p.m.lay, p.m.params, p.d, p.n7);
    let dlogits = &ws.dlogits[..n7 * N_BINS];
    let dhn = buf(&mut ws.t1, n7 * d);
    linear_dx(dhn, dlogits, lin(params, lay.head), n7, N_BINS, d, false);
    linear_dw(&mut grads[lay.head.w..lay.head.w + N_BINS * d], dlogits, &ws.hn[..n7 * d], n7, N_BINS, d);
    let gsel = buf(&mut ws.t2, n7 * d);
    gsel.fill(0.0);
    let lnorm = &params[lay.lnorm..lay.lnorm + d];
    norm_bwd_acc(gsel, &mut grads[lay.lnorm..lay.lnorm + d], &ws.hsel[..n7 * d], dhn, lnorm, p.m.cfg.norm_eps);
}

/// The last block (tail), the other LM blocks and the input dropout: dL/d(LM input) in `ws.g`
/// [r, d].
pub(super) fn lm(p: &Pass, ws: &mut Workspace, grads: &mut [f32]) {
    let (lay, params, d, r, nl) = (p.m.lay, p.m.params, p.d, p.r, p.nl);
    let gsel = &mut ws.t2[..p.n7 * d];
    let g = buf(&mut ws.g, r * d);
    let tail_x = &ws.lx[nl - 1][..r * d];
    let drop = p.dropout.is_some();
    let rope = p.m.rope;
    let c = TailCall { wt: Weights { bp: &lay.lblocks[nl - 1], params }, seqs: &p.seqs, nq: p.n_act, rope };
    tail_bwd(c, grads, tail_x, gsel, g, &mut ws.tail, drop);
    for (l, bp) in lay.lblocks[..nl - 1].iter().enumerate().rev() {
        let x = &ws.lx[l][..r * d];
        let c = BlockCall { wt: Weights { bp, params }, seqs: &p.seqs, rope: Some(rope) };
        block_bwd(c, grads, x, g, &ws.lacts[l], &mut ws.scratch, drop);
    }
    if drop {
        mul_assign(g, &ws.mask0[..r * d]);
    }
}

/// Scatters dL/d(LM input): the image rows into dL/d(projector output) `ws.t1` [rv, d], the
/// token rows into the embedding gradient, the proprio row into the proprio projection's.
pub(super) fn inputs(p: &Pass, ws: &mut Workspace, grads: &mut [f32]) {
    let (lay, d, n, cams, np, prefix) = (p.m.lay, p.d, p.n, p.cams, p.np, p.prefix);
    let g = &ws.g[..p.r * d];
    let dpo = buf(&mut ws.t1, p.rv * d);
    for (j, (i, s)) in p.range.clone().zip(&p.seqs).enumerate() {
        let rows = &g[s.start * d..(s.start + s.len) * d];
        dpo[j * cams * np * d..(j + 1) * cams * np * d].copy_from_slice(&rows[..cams * np * d]);
        for (k, id) in p.token_ids(i).enumerate() {
            let e = lay.embed + id as usize * d;
            add_assign(&mut grads[e..e + d], &rows[(prefix + k) * d..(prefix + k + 1) * d]);
        }
    }
    if let (Some((pl, pin)), Some(pr)) = (p.proprio(), p.layout.proprio_row()) {
        let dt = buf(&mut ws.t2, n * d);
        for (j, s) in p.seqs.iter().enumerate() {
            let row = s.start + pr;
            dt[j * d..(j + 1) * d].copy_from_slice(&g[row * d..(row + 1) * d]);
        }
        linear_dw(&mut grads[pl.w..pl.w + d * PROPRIO_DIM], dt, pin, n, d, PROPRIO_DIM);
        col_sums_acc(&mut grads[pl.bias()..][..d], dt);
    }
}

/// Projector backward, from `ws.t1` = dL/d(projector output): dL/d(vision features) in
/// `ws.t1` [rv, vw].
pub(super) fn projector(p: &Pass, ws: &mut Workspace, grads: &mut [f32]) {
    let (lay, params, d, vw, rv) = (p.m.lay, p.m.params, p.d, p.vw, p.rv);
    let dpo = &ws.t1[..rv * d];
    let ds1 = buf(&mut ws.t2, rv * d);
    linear_dx(ds1, dpo, lin(params, lay.fc2), rv, d, d, false);
    linear_dw(&mut grads[lay.fc2.w..lay.fc2.w + d * d], dpo, &ws.s1[..rv * d], rv, d, d);
    col_sums_acc(&mut grads[lay.fc2.bias()..][..d], dpo);
    let da1 = buf(&mut ws.t3, rv * d);
    silu_bwd_slice(da1, &ws.a1[..rv * d], ds1);
    let dfeats = buf(&mut ws.t1, rv * vw);
    linear_dx(dfeats, da1, lin(params, lay.fc1), rv, d, vw, false);
    linear_dw(&mut grads[lay.fc1.w..lay.fc1.w + d * vw], da1, &ws.feats[..rv * vw], rv, d, vw);
    col_sums_acc(&mut grads[lay.fc1.bias()..][..d], da1);
}

/// Vision backward, from `ws.t1` = dL/d(features): the final norm, the blocks (dL/d(rows) in
/// `ws.gv`) and the position, camera and patch embeddings.
pub(super) fn vision(p: &Pass, ws: &mut Workspace, grads: &mut [f32]) {
    let (lay, params, vw, rv, np, cams) = (p.m.lay, p.m.params, p.vw, p.rv, p.np, p.cams);
    let dfeats = &ws.t1[..rv * vw];
    let gv = buf(&mut ws.gv, rv * vw);
    gv.fill(0.0);
    let vnorm = &params[lay.vnorm..lay.vnorm + vw];
    let vlast = &ws.vx[lay.vblocks.len()][..rv * vw];
    norm_bwd_acc(gv, &mut grads[lay.vnorm..lay.vnorm + vw], vlast, dfeats, vnorm, p.m.cfg.norm_eps);
    let drop = p.dropout.is_some();
    for (l, bp) in lay.vblocks.iter().enumerate().rev() {
        let x = &ws.vx[l][..rv * vw];
        let c = BlockCall { wt: Weights { bp, params }, seqs: &p.vseqs, rope: None };
        block_bwd(c, grads, x, gv, &ws.vacts[l], &mut ws.scratch, drop);
    }
    for (img, rows) in gv.chunks_exact(np * vw).enumerate() {
        add_assign(&mut grads[lay.pos..lay.pos + np * vw], rows);
        if let Some(cam) = lay.cam {
            col_sums_acc(&mut grads[cam + (img % cams) * vw..][..vw], rows);
        }
    }
    col_sums_acc(&mut grads[lay.patch.bias()..][..vw], gv);
    linear_dw(&mut grads[lay.patch.w..lay.patch.w + vw * p.pd], gv, p.patches(), rv, vw, p.pd);
}
