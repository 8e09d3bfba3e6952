//! Forward (and, for training, backward) of the whole VLA over one micro-batch on one thread:
//! ViT over the patches, projector, proprio token, token embeddings, the causal LM and the
//! cross-entropy of the S = chunk x 7 action tokens (paper §III-A's miniVLA policy with action
//! chunks; the same maths as `graph/vla.rs`, the token layout of `sequence.rs`).
//!
//! Sequences are packed without padding: sample i's LM rows are its own
//! `prefix + len_i + S` tokens, and attention runs within each sample. This equals the padded
//! Candle forward because padding only ever comes after a sample's real tokens (see `batch.rs`).
//!
//! [`run`] is the pass's sequence of stages; the stages are in `forward.rs` (vision, projector,
//! LM, head) and `backward.rs` (the same in reverse), which communicate through the
//! [`Workspace`] buffers: every stage reads what the one before it wrote there. The order of the
//! floating-point operations is part of the contract (runs are reproducible bit for bit, and a
//! reordered sum changes the bits), so a stage is only ever moved, never reordered.

mod backward;
mod forward;

use super::block::{BlockActs, BlockScratch, Dropout, Seq};
use super::kernels::cross_entropy_rows;
use super::params::{LinearP, ParamLayout};
use super::tail::TailActs;
use crate::config::VlaConfig;
use crate::ops::rope::RopeTable;
use crate::sequence::{SequenceLayout, N_BINS, PROPRIO_DIM};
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
    let p = Pass::new(m, data, range, dropout);
    ws.fit(m.lay);
    forward::vision(&p, ws);
    forward::projector(&p, ws);
    forward::lm(&p, ws);
    forward::head(&p, ws);
    let logits = &ws.logits[..p.n7 * N_BINS];
    let targets: Vec<u32> = p.range.clone().flat_map(|i| data.actions[i].iter().copied()).collect();
    let Some(train) = train else {
        let (loss_sum, hits) = cross_entropy_rows(logits, &targets, N_BINS, None, 0.0);
        return Outcome { loss_sum, hits };
    };
    let dlogits = super::block::buf(&mut ws.dlogits, p.n7 * N_BINS);
    let (loss_sum, hits) = cross_entropy_rows(logits, &targets, N_BINS, Some(&mut *dlogits), train.scale);
    let grads = train.grads;
    backward::head(&p, ws, grads);
    backward::lm(&p, ws, grads);
    backward::inputs(&p, ws, grads);
    backward::projector(&p, ws, grads);
    backward::vision(&p, ws, grads);
    Outcome { loss_sum, hits }
}

impl Workspace {
    /// One activation buffer per vision block input (and output), per LM block input, and the
    /// saved activations of every block but the LM's last (the tail keeps its own).
    fn fit(&mut self, lay: &ParamLayout) {
        let ws_len = |v: &mut Vec<Vec<f32>>, k: usize| v.resize_with(k, Vec::new);
        ws_len(&mut self.vx, lay.vblocks.len() + 1);
        let nl = lay.lblocks.len();
        ws_len(&mut self.lx, nl);
        self.vacts.resize_with(lay.vblocks.len(), Default::default);
        self.lacts.resize_with(nl - 1, Default::default);
    }
}

/// The sizes and the packing of one micro-batch, fixed before its pass starts.
struct Pass<'a> {
    m: &'a Model<'a>,
    data: &'a EngineBatch,
    range: Range<usize>,
    dropout: Option<(f32, u64)>,
    layout: SequenceLayout,
    /// Cameras, patches per image, vision width, LM width, patch floats (3 p^2).
    cams: usize,
    np: usize,
    vw: usize,
    d: usize,
    pd: usize,
    /// Samples, and vision rows (`n * cams * np`).
    n: usize,
    rv: usize,
    /// LM rows before the text, and action rows per sample (S).
    prefix: usize,
    n_act: usize,
    /// LM blocks.
    nl: usize,
    /// Packed LM rows, and action rows of the micro-batch (`n * S`).
    r: usize,
    n7: usize,
    /// Each image's rows (vision attention runs within one image) and each sample's LM rows.
    vseqs: Vec<Seq>,
    seqs: Vec<Seq>,
}

impl<'a> Pass<'a> {
    fn new(m: &'a Model<'a>, data: &'a EngineBatch, range: Range<usize>, dropout: Option<(f32, u64)>) -> Self {
        let cfg = m.cfg;
        let (cams, np, vw, d) = (cfg.num_cameras(), cfg.patches_per_image(), cfg.vision_width, cfg.width);
        let pd = 3 * cfg.patch_size * cfg.patch_size;
        let n = range.len();
        let layout = cfg.layout();
        let n_act = layout.action_tokens();
        let vheads = cfg.vision_heads;
        let vseqs: Vec<Seq> =
            (0..n * cams).map(|i| Seq { start: i * np, len: np, p_off: i * vheads * np * np }).collect();
        // ---- LM input: [image tokens | proprio | text | BOA | slots] per sample, packed.
        let mut seqs = Vec::with_capacity(n);
        let mut start = 0;
        for i in range.clone() {
            let len = layout.seq_len(data.text[i].len());
            let p_off = seqs.last().map_or(0, |s: &Seq| s.p_off + cfg.heads * s.len * s.len);
            seqs.push(Seq { start, len, p_off });
            start += len;
        }
        Self {
            m,
            data,
            dropout,
            layout,
            cams,
            np,
            vw,
            d,
            pd,
            n,
            rv: n * cams * np,
            prefix: layout.prefix_len(),
            n_act,
            nl: m.lay.lblocks.len(),
            r: start,
            n7: n * n_act,
            vseqs,
            seqs,
            range,
        }
    }

    /// The dropout of the block (or mask) numbered `k`; its seed depends on the micro-batch.
    fn seed(&self, k: u64) -> Option<Dropout> {
        let start = self.range.start as u64;
        self.dropout.map(|(p, s)| Dropout { p, seed: s ^ (start << 32) ^ k.wrapping_mul(0x2545_F491_4F6C_DD1D) })
    }

    /// The micro-batch's patch rows [rv, pd].
    fn patches(&self) -> &'a [f32] {
        let per = self.cams * self.np * self.pd;
        &self.data.patches[self.range.start * per..self.range.end * per]
    }

    /// The proprio projection and the micro-batch's proprio rows [n, 8], when the model has a
    /// proprio token.
    fn proprio(&self) -> Option<(LinearP, &'a [f32])> {
        match (self.m.lay.proprio, &self.data.proprio) {
            (Some(pl), Some(p)) => Some((pl, &p[self.range.start * PROPRIO_DIM..self.range.end * PROPRIO_DIM])),
            _ => None,
        }
    }

    /// The input token ids after the prefix of sample `i`.
    fn token_ids(&self, i: usize) -> impl Iterator<Item = u32> + '_ {
        self.layout.input_ids(&self.data.text[i], Some(&self.data.actions[i]))
    }
}
