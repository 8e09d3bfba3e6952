//! Forward (and, for training, backward) of the whole VLA over one micro-batch on one thread:
//! ViT over the patches, projector, proprio token, token embeddings, the causal LM and the
//! cross-entropy of the S = chunk x 7 action tokens (paper §III-A's miniVLA policy with action
//! chunks; the same maths as `graph/vla.rs`, the token layout of `sequence.rs`).
//!
//! Sequences are packed without padding: sample i's LM rows are its own
//! `prefix + len_i + S` tokens, and attention runs within each sample. This equals the padded
//! Candle forward because padding only ever comes after a sample's real tokens (see `batch.rs`).

use super::block::{block_bwd, block_fwd, buf, BlockActs, BlockCall, BlockScratch, Dropout, Seq, Weights};
use super::gemm::{linear_dw, linear_dx, linear_fwd};
use super::kernels::{add_assign, add_rows, col_sums_acc, cross_entropy_rows, dropout_mask, mul_assign, rms_bwd_acc};
use super::params::{LinearP, ParamLayout};
use super::tail::{tail_bwd, tail_fwd, TailActs, TailCall};
use crate::config::VlaConfig;
use crate::ops::rmsnorm::norm_rows;
use crate::ops::rope::RopeTable;
use crate::ops::silu::{silu_bwd_slice, silu_slice};
use crate::sequence::{N_BINS, PROPRIO_DIM};
use std::ops::Range;

/// The batch in the engine's form (validated by the caller).
pub(crate) struct EngineBatch {
    /// Normalised patches [B * cams * N, 3 p^2], rows ordered (sample, camera, patch).
    pub patches: Vec<f32>,
    /// Proprioception [B, 8] when the model uses it.
    pub proprio: Option<Vec<f32>>,
    /// Real text tokens per sample.
    pub text: Vec<Vec<u32>>,
    /// The S = chunk x 7 target action tokens per sample.
    pub actions: Vec<Vec<u32>>,
}

/// Read-only model state shared by all micro-batches.
pub(crate) struct Model<'a> {
    pub cfg: &'a VlaConfig,
    pub lay: &'a ParamLayout,
    pub rope: &'a RopeTable,
    pub params: &'a [f32],
}

/// Per-thread buffers, reused across micro-batches and steps.
#[derive(Default)]
pub(crate) struct Workspace {
    vx: Vec<Vec<f32>>,
    vacts: Vec<BlockActs>,
    feats: Vec<f32>,
    a1: Vec<f32>,
    s1: Vec<f32>,
    po: Vec<f32>,
    ptok: Vec<f32>,
    lx: Vec<Vec<f32>>,
    lacts: Vec<BlockActs>,
    tail: TailActs,
    mask0: Vec<f32>,
    hsel: Vec<f32>,
    hn: Vec<f32>,
    logits: Vec<f32>,
    dlogits: Vec<f32>,
    g: Vec<f32>,
    gv: Vec<f32>,
    t1: Vec<f32>,
    t2: Vec<f32>,
    t3: Vec<f32>,
    scratch: BlockScratch,
}

/// Summed loss and hit count of a micro-batch.
pub(crate) struct Outcome {
    pub loss_sum: f64,
    pub hits: usize,
}

/// What a training micro-batch needs besides the model and data.
pub(crate) struct Train<'a> {
    /// The flat gradient accumulator of this thread.
    pub grads: &'a mut [f32],
    /// dL/dlogit scale: 1 / (S * batch size) for the batch mean.
    pub scale: f32,
}

fn lin(params: &[f32], l: LinearP) -> &[f32] {
    &params[l.w..l.w + l.out * l.inp]
}

/// Forward of samples `range` (and backward when `train` is given, dropout with `dropout`).
pub(crate) fn run(
    m: &Model,
    data: &EngineBatch,
    range: Range<usize>,
    ws: &mut Workspace,
    train: Option<Train>,
    dropout: Option<(f32, u64)>,
) -> Outcome {
    let (cfg, lay, params) = (m.cfg, m.lay, m.params);
    let (cams, np, vw, d) = (cfg.num_cameras(), cfg.patches_per_image(), cfg.vision_width, cfg.width);
    let pd = 3 * cfg.patch_size * cfg.patch_size;
    let n = range.len();
    let rv = n * cams * np;
    let layout = cfg.layout();
    let prefix = layout.prefix_len();
    let n_act = layout.action_tokens();
    let seed = |k: u64| {
        dropout
            .map(|(p, s)| Dropout { p, seed: s ^ ((range.start as u64) << 32) ^ k.wrapping_mul(0x2545_F491_4F6C_DD1D) })
    };
    let ws_len = |v: &mut Vec<Vec<f32>>, k: usize| v.resize_with(k, Vec::new);
    ws_len(&mut ws.vx, lay.vblocks.len() + 1);
    let nl = lay.lblocks.len();
    ws_len(&mut ws.lx, nl);
    ws.vacts.resize_with(lay.vblocks.len(), Default::default);
    ws.lacts.resize_with(nl - 1, Default::default);

    // ---- Vision: patch embedding + position (+ camera) embedding, blocks, final norm.
    let patches = &data.patches[range.start * cams * np * pd..range.end * cams * np * pd];
    let vx0 = buf(&mut ws.vx[0], rv * vw);
    linear_fwd(vx0, patches, lin(params, lay.patch), rv, vw, pd);
    add_rows(vx0, &params[lay.patch.bias()..][..vw]);
    for (img, rows) in vx0.chunks_exact_mut(np * vw).enumerate() {
        add_assign(rows, &params[lay.pos..lay.pos + np * vw]);
        if let Some(cam) = lay.cam {
            add_rows(rows, &params[cam + (img % cams) * vw..][..vw]);
        }
    }
    let vheads = cfg.vision_heads;
    let vseqs: Vec<Seq> = (0..n * cams).map(|i| Seq { start: i * np, len: np, p_off: i * vheads * np * np }).collect();
    for (l, bp) in lay.vblocks.iter().enumerate() {
        let (lo, hi) = ws.vx.split_at_mut(l + 1);
        let out = buf(&mut hi[0], rv * vw);
        let c = BlockCall { wt: Weights { bp, params }, seqs: &vseqs, rope: None };
        block_fwd(c, &lo[l][..rv * vw], out, &mut ws.vacts[l], seed(l as u64));
    }
    let vlast = &ws.vx[lay.vblocks.len()][..rv * vw];
    let feats = buf(&mut ws.feats, rv * vw);
    norm_rows(feats, vlast, &params[lay.vnorm..lay.vnorm + vw], cfg.norm_eps);
    // ---- Projector fc2(silu(fc1(x))).
    let a1 = buf(&mut ws.a1, rv * d);
    linear_fwd(a1, feats, lin(params, lay.fc1), rv, d, vw);
    add_rows(a1, &params[lay.fc1.bias()..][..d]);
    let s1 = buf(&mut ws.s1, rv * d);
    silu_slice(s1, a1);
    let po = buf(&mut ws.po, rv * d);
    linear_fwd(po, s1, lin(params, lay.fc2), rv, d, d);
    add_rows(po, &params[lay.fc2.bias()..][..d]);
    let ptok = match (lay.proprio, &data.proprio) {
        (Some(pl), Some(p)) => {
            let t = buf(&mut ws.ptok, n * d);
            linear_fwd(t, &p[range.start * PROPRIO_DIM..range.end * PROPRIO_DIM], lin(params, pl), n, d, PROPRIO_DIM);
            add_rows(t, &params[pl.bias()..][..d]);
            Some(&*t)
        }
        _ => None,
    };

    // ---- LM input: [image tokens | proprio | text | BOA | slots] per sample, packed.
    let mut seqs = Vec::with_capacity(n);
    let mut start = 0;
    for i in range.clone() {
        let len = layout.seq_len(data.text[i].len());
        let p_off = seqs.last().map_or(0, |s: &Seq| s.p_off + cfg.heads * s.len * s.len);
        seqs.push(Seq { start, len, p_off });
        start += len;
    }
    let r = start;
    let token_ids = |i: usize| layout.input_ids(&data.text[i], Some(&data.actions[i]));
    let x0 = buf(&mut ws.lx[0], r * d);
    for (j, (i, s)) in range.clone().zip(&seqs).enumerate() {
        let rows = &mut x0[s.start * d..(s.start + s.len) * d];
        rows[..cams * np * d].copy_from_slice(&po[j * cams * np * d..(j + 1) * cams * np * d]);
        if let (Some(t), Some(pr)) = (ptok, layout.proprio_row()) {
            rows[pr * d..(pr + 1) * d].copy_from_slice(&t[j * d..(j + 1) * d]);
        }
        for (k, id) in token_ids(i).enumerate() {
            let e = lay.embed + id as usize * d;
            rows[(prefix + k) * d..(prefix + k + 1) * d].copy_from_slice(&params[e..e + d]);
        }
    }
    if let Some(dr) = seed(1000) {
        let mk = buf(&mut ws.mask0, r * d);
        dropout_mask(mk, dr.p, dr.seed);
        mul_assign(x0, mk);
    }
    for (l, bp) in lay.lblocks[..nl - 1].iter().enumerate() {
        let (lo, hi) = ws.lx.split_at_mut(l + 1);
        let out = buf(&mut hi[0], r * d);
        let c = BlockCall { wt: Weights { bp, params }, seqs: &seqs, rope: Some(m.rope) };
        block_fwd(c, &lo[l][..r * d], out, &mut ws.lacts[l], seed(100 + l as u64));
    }
    // The last block only at the action rows (the last S of each sequence): see `tail.rs`.
    let n7 = n * n_act;
    let hsel = buf(&mut ws.hsel, n7 * d);
    let tail_seed = seed(100 + nl as u64 - 1);
    let tail = TailCall { wt: Weights { bp: &lay.lblocks[nl - 1], params }, seqs: &seqs, nq: n_act, rope: m.rope };
    tail_fwd(tail, &ws.lx[nl - 1][..r * d], hsel, &mut ws.tail, tail_seed);

    // ---- Action rows -> final norm -> head -> cross-entropy.
    let lnorm = &params[lay.lnorm..lay.lnorm + d];
    let hn = buf(&mut ws.hn, n7 * d);
    norm_rows(hn, hsel, lnorm, cfg.norm_eps);
    let logits = buf(&mut ws.logits, n7 * N_BINS);
    linear_fwd(logits, hn, lin(params, lay.head), n7, N_BINS, d);
    let targets: Vec<u32> = range.clone().flat_map(|i| data.actions[i].iter().copied()).collect();
    let Some(train) = train else {
        let (loss_sum, hits) = cross_entropy_rows(logits, &targets, N_BINS, None, 0.0);
        return Outcome { loss_sum, hits };
    };
    let grads = train.grads;
    let dlogits = buf(&mut ws.dlogits, n7 * N_BINS);
    let (loss_sum, hits) = cross_entropy_rows(logits, &targets, N_BINS, Some(&mut *dlogits), train.scale);

    // ======== Backward.
    let dhn = buf(&mut ws.t1, n7 * d);
    linear_dx(dhn, dlogits, lin(params, lay.head), n7, N_BINS, d, false);
    linear_dw(&mut grads[lay.head.w..lay.head.w + N_BINS * d], dlogits, hn, n7, N_BINS, d);
    let gsel = buf(&mut ws.t2, n7 * d);
    gsel.fill(0.0);
    rms_bwd_acc(gsel, &mut grads[lay.lnorm..lay.lnorm + d], hsel, dhn, lnorm, cfg.norm_eps);
    let g = buf(&mut ws.g, r * d);
    let tail_x = &ws.lx[nl - 1][..r * d];
    let drop = dropout.is_some();
    tail_bwd(tail, grads, tail_x, gsel, g, &mut ws.tail, drop);
    for (l, bp) in lay.lblocks[..nl - 1].iter().enumerate().rev() {
        let x = &ws.lx[l][..r * d];
        let c = BlockCall { wt: Weights { bp, params }, seqs: &seqs, rope: Some(m.rope) };
        block_bwd(c, grads, x, g, &ws.lacts[l], &mut ws.scratch, dropout.is_some());
    }
    if dropout.is_some() {
        mul_assign(g, &ws.mask0[..r * d]);
    }
    let dpo = buf(&mut ws.t1, rv * d);
    for (j, (i, s)) in range.clone().zip(&seqs).enumerate() {
        let rows = &g[s.start * d..(s.start + s.len) * d];
        dpo[j * cams * np * d..(j + 1) * cams * np * d].copy_from_slice(&rows[..cams * np * d]);
        for (k, id) in token_ids(i).enumerate() {
            let e = lay.embed + id as usize * d;
            add_assign(&mut grads[e..e + d], &rows[(prefix + k) * d..(prefix + k + 1) * d]);
        }
    }
    if let (Some(pl), Some(p), Some(pr)) = (lay.proprio, &data.proprio, layout.proprio_row()) {
        let dt = buf(&mut ws.t2, n * d);
        for (j, s) in seqs.iter().enumerate() {
            let row = s.start + pr;
            dt[j * d..(j + 1) * d].copy_from_slice(&g[row * d..(row + 1) * d]);
        }
        let pin = &p[range.start * PROPRIO_DIM..range.end * PROPRIO_DIM];
        linear_dw(&mut grads[pl.w..pl.w + d * PROPRIO_DIM], dt, pin, n, d, PROPRIO_DIM);
        col_sums_acc(&mut grads[pl.bias()..][..d], dt);
    }
    // Projector backward.
    let ds1 = buf(&mut ws.t2, rv * d);
    linear_dx(ds1, dpo, lin(params, lay.fc2), rv, d, d, false);
    linear_dw(&mut grads[lay.fc2.w..lay.fc2.w + d * d], dpo, s1, rv, d, d);
    col_sums_acc(&mut grads[lay.fc2.bias()..][..d], dpo);
    let da1 = buf(&mut ws.t3, rv * d);
    silu_bwd_slice(da1, a1, ds1);
    let dfeats = buf(&mut ws.t1, rv * vw);
    linear_dx(dfeats, da1, lin(params, lay.fc1), rv, d, vw, false);
    linear_dw(&mut grads[lay.fc1.w..lay.fc1.w + d * vw], da1, feats, rv, d, vw);
    col_sums_acc(&mut grads[lay.fc1.bias()..][..d], da1);
    // Vision backward.
    let gv = buf(&mut ws.gv, rv * vw);
    gv.fill(0.0);
    let vnorm = &params[lay.vnorm..lay.vnorm + vw];
    rms_bwd_acc(gv, &mut grads[lay.vnorm..lay.vnorm + vw], vlast, dfeats, vnorm, cfg.norm_eps);
    for (l, bp) in lay.vblocks.iter().enumerate().rev() {
        let x = &ws.vx[l][..rv * vw];
        let c = BlockCall { wt: Weights { bp, params }, seqs: &vseqs, rope: None };
        block_bwd(c, grads, x, gv, &ws.vacts[l], &mut ws.scratch, dropout.is_some());
    }
    for (img, rows) in gv.chunks_exact(np * vw).enumerate() {
        add_assign(&mut grads[lay.pos..lay.pos + np * vw], rows);
        if let Some(cam) = lay.cam {
            col_sums_acc(&mut grads[cam + (img % cams) * vw..][..vw], rows);
        }
    }
    col_sums_acc(&mut grads[lay.patch.bias()..][..vw], gv);
    linear_dw(&mut grads[lay.patch.w..lay.patch.w + vw * pd], gv, patches, rv, vw, pd);
    Outcome { loss_sum, hits }
}
