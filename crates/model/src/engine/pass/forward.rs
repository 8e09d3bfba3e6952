//! The forward stages of a pass, each writing its output into the [`Workspace`] for the next:
//! the ViT over the patches (patch, position and camera embeddings, blocks, final norm), the
//! projector `fc2(silu(fc1(x)))` and the proprio token, the LM over the packed sequences (the
//! last block only at the action rows, `tail.rs`), and the head over those rows.

use super::{lin, Pass, Workspace};
use crate::engine::block::{block_fwd, buf, BlockCall, Weights};
use crate::engine::gemm::linear_fwd;
use crate::engine::kernels::{add_assign, add_rows, dropout_mask, mul_assign};
use crate::engine::tail::{tail_fwd, TailCall};
use crate::ops::rmsnorm::norm_rows;
use crate::ops::silu::silu_slice;
use crate::sequence::{N_BINS, PROPRIO_DIM};

/// Patch embedding + position (+ camera) embedding, the vision blocks and the final norm:
/// `ws.vx[l]` holds block l's input, `ws.feats` the normed features [rv, vw].
pub(super) fn vision(p: &Pass, ws: &mut Workspace) {
    let (lay, params) = (p.m.lay, p.m.params);
    let (cams, np, vw, rv) = (p.cams, p.np, p.vw, p.rv);
    let vx0 = buf(&mut ws.vx[0], rv * vw);
    linear_fwd(vx0, p.patches(), lin(params, lay.patch), rv, vw, p.pd);
    add_rows(vx0, &params[lay.patch.bias()..][..vw]);
    for (img, rows) in vx0.chunks_exact_mut(np * vw).enumerate() {
        add_assign(rows, &params[lay.pos..lay.pos + np * vw]);
        if let Some(cam) = lay.cam {
            add_rows(rows, &params[cam + (img % cams) * vw..][..vw]);
        }
    }
    for (l, bp) in lay.vblocks.iter().enumerate() {
        let (lo, hi) = ws.vx.split_at_mut(l + 1);
        let out = buf(&mut hi[0], rv * vw);
        let c = BlockCall { wt: Weights { bp, params }, seqs: &p.vseqs, rope: None };
        block_fwd(c, &lo[l][..rv * vw], out, &mut ws.vacts[l], p.seed(l as u64));
    }
    let vlast = &ws.vx[lay.vblocks.len()][..rv * vw];
    let feats = buf(&mut ws.feats, rv * vw);
    norm_rows(feats, vlast, &params[lay.vnorm..lay.vnorm + vw], p.m.cfg.norm_eps);
}

/// The projector into the LM width (`ws.a1`, `ws.s1`, output `ws.po` [rv, d]) and the proprio
/// token (`ws.ptok` [n, d]) when the model has one.
pub(super) fn projector(p: &Pass, ws: &mut Workspace) {
    let (lay, params) = (p.m.lay, p.m.params);
    let (rv, vw, d) = (p.rv, p.vw, p.d);
    let feats = &ws.feats[..rv * vw];
    let a1 = buf(&mut ws.a1, rv * d);
    linear_fwd(a1, feats, lin(params, lay.fc1), rv, d, vw);
    add_rows(a1, &params[lay.fc1.bias()..][..d]);
    let s1 = buf(&mut ws.s1, rv * d);
    silu_slice(s1, a1);
    let po = buf(&mut ws.po, rv * d);
    linear_fwd(po, s1, lin(params, lay.fc2), rv, d, d);
    add_rows(po, &params[lay.fc2.bias()..][..d]);
    if let Some((pl, pin)) = p.proprio() {
        let t = buf(&mut ws.ptok, p.n * d);
        linear_fwd(t, pin, lin(params, pl), p.n, d, PROPRIO_DIM);
        add_rows(t, &params[pl.bias()..][..d]);
    }
}

/// The LM input rows (image tokens, proprio token, token embeddings; input dropout in
/// `ws.mask0`), the LM blocks but the last (`ws.lx[l]` holds block l's input), and the last
/// block at the action rows only (`ws.hsel` [n7, d]).
pub(super) fn lm(p: &Pass, ws: &mut Workspace) {
    let (lay, params) = (p.m.lay, p.m.params);
    let (cams, np, d, r, nl, prefix) = (p.cams, p.np, p.d, p.r, p.nl, p.prefix);
    let po = &ws.po[..p.rv * d];
    let ptok = p.proprio().map(|_| &ws.ptok[..p.n * d]);
    let x0 = buf(&mut ws.lx[0], r * d);
    for (j, (i, s)) in p.range.clone().zip(&p.seqs).enumerate() {
        let rows = &mut x0[s.start * d..(s.start + s.len) * d];
        rows[..cams * np * d].copy_from_slice(&po[j * cams * np * d..(j + 1) * cams * np * d]);
        if let (Some(t), Some(pr)) = (ptok, p.layout.proprio_row()) {
            rows[pr * d..(pr + 1) * d].copy_from_slice(&t[j * d..(j + 1) * d]);
        }
        for (k, id) in p.token_ids(i).enumerate() {
            let e = lay.embed + id as usize * d;
            rows[(prefix + k) * d..(prefix + k + 1) * d].copy_from_slice(&params[e..e + d]);
        }
    }
    if let Some(dr) = p.seed(1000) {
        let mk = buf(&mut ws.mask0, r * d);
        dropout_mask(mk, dr.p, dr.seed);
        mul_assign(x0, mk);
    }
    for (l, bp) in lay.lblocks[..nl - 1].iter().enumerate() {
        let (lo, hi) = ws.lx.split_at_mut(l + 1);
        let out = buf(&mut hi[0], r * d);
        let c = BlockCall { wt: Weights { bp, params }, seqs: &p.seqs, rope: Some(p.m.rope) };
        block_fwd(c, &lo[l][..r * d], out, &mut ws.lacts[l], p.seed(100 + l as u64));
    }
    // The last block only at the action rows (the last S of each sequence): see `tail.rs`.
    let hsel = buf(&mut ws.hsel, p.n7 * d);
    let tail_seed = p.seed(100 + nl as u64 - 1);
    let c = TailCall { wt: Weights { bp: &lay.lblocks[nl - 1], params }, seqs: &p.seqs, nq: p.n_act, rope: p.m.rope };
    tail_fwd(c, &ws.lx[nl - 1][..r * d], hsel, &mut ws.tail, tail_seed);
}

/// Action rows -> final norm (`ws.hn`) -> head: the logits `ws.logits` [n7, 256].
pub(super) fn head(p: &Pass, ws: &mut Workspace) {
    let (lay, params, d, n7) = (p.m.lay, p.m.params, p.d, p.n7);
    let lnorm = &params[lay.lnorm..lay.lnorm + d];
    let hn = buf(&mut ws.hn, n7 * d);
    norm_rows(hn, &ws.hsel[..n7 * d], lnorm, p.m.cfg.norm_eps);
    let logits = buf(&mut ws.logits, n7 * N_BINS);
    linear_fwd(logits, hn, lin(params, lay.head), n7, N_BINS, d);
}
