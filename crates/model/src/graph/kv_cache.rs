//! Key/value cache for greedy action decoding. Per layer it holds rotated keys and values
//! [B, H, cap, hd]. The prefill stores positions 0..T of the full-sequence pass; each decode step
//! writes sample b's new token at slot `pos[b]` and attends to slots `0..=pos[b]`. Because every
//! sample's real tokens are contiguous from slot 0 (text padding sits after its BOA token), slots
//! past a short sample's BOA hold padding that is overwritten before it could ever be read.

use crate::ops::rope::RopeTable;
use crate::ops::simd::dot;
use crate::ops::softmax::softmax_row;
use candle_core::{bail, Result};
use rayon::prelude::*;

#[derive(Debug, Clone)]
pub struct KvCache {
    batch: usize,
    heads: usize,
    head_dim: usize,
    cap: usize,
    k: Vec<Vec<f32>>,
    v: Vec<Vec<f32>>,
}

impl KvCache {
    pub fn new(layers: usize, batch: usize, heads: usize, head_dim: usize, cap: usize) -> Self {
        let n = batch * heads * cap * head_dim;
        Self { batch, heads, head_dim, cap, k: vec![vec![0.0; n]; layers], v: vec![vec![0.0; n]; layers] }
    }

    pub fn capacity(&self) -> usize {
        self.cap
    }

    fn width(&self) -> usize {
        self.heads * self.head_dim
    }

    /// Stores keys (rotated at positions 0..t) and values of `qkv` [B, t, 3D] for `layer`.
    pub fn store_prefill(&mut self, layer: usize, qkv: &[f32], t: usize, rope: Option<&RopeTable>) -> Result<()> {
        let (d, hd, h, cap) = (self.width(), self.head_dim, self.heads, self.cap);
        if t > cap || qkv.len() != self.batch * t * 3 * d || layer >= self.k.len() {
            bail!("kv-cache prefill: {t} positions for capacity {cap}, {} values, layer {layer}", qkv.len());
        }
        let (ks, vs) = (&mut self.k[layer], &mut self.v[layer]);
        ks.par_chunks_mut(cap * hd).zip(vs.par_chunks_mut(cap * hd)).enumerate().for_each(|(bh, (kc, vc))| {
            let (bi, hi) = (bh / h, bh % h);
            for ti in 0..t {
                let row = &qkv[(bi * t + ti) * 3 * d..][..3 * d];
                let (src_k, src_v) = (&row[d + hi * hd..][..hd], &row[2 * d + hi * hd..][..hd]);
                let dst_k = &mut kc[ti * hd..(ti + 1) * hd];
                match rope {
                    Some(r) => r.rotate(dst_k, src_k, ti, false),
                    None => dst_k.copy_from_slice(src_k),
                }
                vc[ti * hd..(ti + 1) * hd].copy_from_slice(src_v);
            }
        });
        Ok(())
    }

    /// Attention output [B, D] for one new token per sample (`qkv` [B, 1, 3D]) at `pos[b]`.
    pub fn decode_attend(
        &mut self,
        layer: usize,
        qkv: &[f32],
        pos: &[usize],
        rope: Option<&RopeTable>,
    ) -> Result<Vec<f32>> {
        let (d, hd, h, cap) = (self.width(), self.head_dim, self.heads, self.cap);
        if pos.len() != self.batch || qkv.len() != self.batch * 3 * d || layer >= self.k.len() {
            bail!("kv-cache decode: {} positions / {} values for batch {}", pos.len(), qkv.len(), self.batch);
        }
        if let Some(&p) = pos.iter().find(|&&p| p >= cap) {
            bail!("kv-cache decode: position {p} beyond capacity {cap}");
        }
        let scale = 1.0 / (hd as f32).sqrt();
        let (ks, vs) = (&mut self.k[layer], &mut self.v[layer]);
        let heads_out: Vec<Vec<f32>> = ks
            .par_chunks_mut(cap * hd)
            .zip(vs.par_chunks_mut(cap * hd))
            .enumerate()
            .map(|(bh, (kc, vc))| {
                let (bi, hi) = (bh / h, bh % h);
                let p = pos[bi];
                let row = &qkv[bi * 3 * d..][..3 * d];
                let mut q = vec![0f32; hd];
                match rope {
                    Some(r) => {
                        r.rotate(&mut q, &row[hi * hd..][..hd], p, false);
                        r.rotate(&mut kc[p * hd..(p + 1) * hd], &row[d + hi * hd..][..hd], p, false);
                    }
                    None => {
                        q.copy_from_slice(&row[hi * hd..][..hd]);
                        kc[p * hd..(p + 1) * hd].copy_from_slice(&row[d + hi * hd..][..hd]);
                    }
                }
                vc[p * hd..(p + 1) * hd].copy_from_slice(&row[2 * d + hi * hd..][..hd]);
                let mut scores: Vec<f32> = (0..=p).map(|j| dot(&q, &kc[j * hd..(j + 1) * hd])).collect();
                softmax_row(&mut scores, p + 1, scale);
                let mut out = vec![0f32; hd];
                for (j, &w) in scores.iter().enumerate() {
                    for (o, &x) in out.iter_mut().zip(&vc[j * hd..(j + 1) * hd]) {
                        *o += w * x;
                    }
                }
                out
            })
            .collect();
        let mut out = vec![0f32; self.batch * d];
        for (bh, o) in heads_out.iter().enumerate() {
            let (bi, hi) = (bh / h, bh % h);
            out[bi * d + hi * hd..][..hd].copy_from_slice(o);
        }
        Ok(out)
    }
}
