//! Multi-head self-attention module (Llama-style: no biases, RoPE in the decoder, none in the
//! ViT, which uses learned position embeddings). One fused `qkv_proj` [3D, D] feeds either the
//! fused attention kernel or the composed reference path (`BlockConfig::fused_attention`).

use super::kv_cache::KvCache;
use super::layers::{linear, BlockConfig, INIT_STD};
use crate::ops::attention::{composed_attention, fused_attention};
use crate::ops::rope::RopeTable;
use crate::ops::with_f32;
use candle_core::{Module, Result, Tensor};
use candle_nn::{Linear, VarBuilder};
use std::sync::Arc;

#[derive(Debug, Clone)]
pub struct Attention {
    pub(crate) qkv_proj: Linear,
    pub(crate) o_proj: Linear,
    pub(crate) heads: usize,
    pub(crate) causal: bool,
    fused: bool,
    pub(crate) rope: Option<Arc<RopeTable>>,
}

impl Attention {
    pub fn new(cfg: &BlockConfig, rope: Option<Arc<RopeTable>>, vb: VarBuilder) -> Result<Self> {
        Ok(Self {
            qkv_proj: linear(cfg.width, 3 * cfg.width, false, INIT_STD, vb.pp("qkv_proj"))?,
            o_proj: linear(cfg.width, cfg.width, false, cfg.out_std, vb.pp("o_proj"))?,
            heads: cfg.heads,
            causal: cfg.causal,
            fused: cfg.fused_attention,
            rope,
        })
    }

    /// Full-sequence attention; when `cache` is given, also stores this layer's rotated keys and
    /// values for positions 0..T. [B, T, D] -> [B, T, D]
    pub fn forward_cached(&self, x: &Tensor, cache: Option<(&mut KvCache, usize)>) -> Result<Tensor> {
        let qkv = self.qkv_proj.forward(x)?; // [B, T, 3D]
        if let Some((cache, layer)) = cache {
            let t = qkv.dim(1)?;
            with_f32(&qkv, "kv-cache prefill", |data| cache.store_prefill(layer, data, t, self.rope.as_deref()))?;
        }
        let ctx = if self.fused {
            fused_attention(&qkv, self.heads, self.causal, self.rope.as_ref())?
        } else {
            composed_attention(&qkv, self.heads, self.causal, self.rope.as_ref())?
        }; // [B, T, D]
        self.o_proj.forward(&ctx)
    }

    /// One new token per sample at position `pos[b]`, attending to cache slots `0..=pos[b]`.
    /// [B, 1, D] -> [B, 1, D]
    pub fn decode_step(&self, x: &Tensor, cache: &mut KvCache, layer: usize, pos: &[usize]) -> Result<Tensor> {
        let qkv = self.qkv_proj.forward(x)?; // [B, 1, 3D]
        let (b, _, c) = qkv.dims3()?;
        let ctx =
            with_f32(&qkv, "kv-cache decode", |data| cache.decode_attend(layer, data, pos, self.rope.as_deref()))?;
        let ctx = Tensor::from_vec(ctx, (b, 1, c / 3), x.device())?;
        self.o_proj.forward(&ctx)
    }
}

impl Module for Attention {
    /// [B, T, D] -> [B, T, D]
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        self.forward_cached(x, None)
    }
}
