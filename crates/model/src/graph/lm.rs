//! The small Llama/Qwen-style decoder: token embedding (text vocab, then the 256 action bins,
//! then BOA), causal pre-norm blocks with RoPE and SwiGLU, final RMSNorm. Image / proprio tokens
//! enter as embeddings (`inputs_embeds`); the action head lives in `graph/vla.rs`.

use super::block::Block;
use super::kv_cache::KvCache;
use super::layers::{BlockConfig, RmsNorm, INIT_STD};
use crate::config::VlaConfig;
use crate::ops::rope::RopeTable;
use candle_core::{Module, Result, Tensor};
use candle_nn::{Embedding, Init, VarBuilder};
use std::sync::Arc;

#[derive(Debug, Clone)]
pub struct Lm {
    pub(crate) embed_tokens: Embedding,
    pub(crate) layers: Vec<Block>,
    pub(crate) norm: RmsNorm,
    heads: usize,
    head_dim: usize,
    max_pos: usize,
}

impl Lm {
    pub fn new(cfg: &VlaConfig, vb: VarBuilder) -> Result<Self> {
        let d = cfg.width;
        let block_cfg = BlockConfig {
            width: d,
            heads: cfg.heads,
            mlp_hidden: cfg.mlp_hidden,
            causal: true,
            eps: cfg.norm_eps,
            dropout: cfg.dropout,
            fused_attention: cfg.fused_attention,
            out_std: INIT_STD / (2.0 * cfg.layers as f64).sqrt(),
        };
        let head_dim = d / cfg.heads;
        let max_pos = cfg.max_seq_len();
        let rope = Arc::new(RopeTable::new(head_dim, max_pos, cfg.rope_theta));
        let emb = vb.get_with_hints(
            (cfg.lm_vocab_size(), d),
            "embed_tokens.weight",
            Init::Randn { mean: 0.0, stdev: INIT_STD },
        )?;
        Ok(Self {
            embed_tokens: Embedding::new(emb, d),
            layers: (0..cfg.layers)
                .map(|i| Block::new(&block_cfg, Some(rope.clone()), vb.pp(format!("layers.{i}"))))
                .collect::<Result<_>>()?,
            norm: RmsNorm::new(d, cfg.norm_eps, vb.pp("norm"))?,
            heads: cfg.heads,
            head_dim,
            max_pos,
        })
    }

    /// Token ids [B, L] (u32) -> embeddings [B, L, D].
    pub fn embed(&self, ids: &Tensor) -> Result<Tensor> {
        self.embed_tokens.forward(ids)
    }

    /// Hidden states [B, T, D] -> [B, T, D] (before the final norm). With `cache`, the rotated
    /// keys and values of every layer are stored for decoding.
    pub fn forward_t(&self, x: &Tensor, train: bool, mut cache: Option<&mut KvCache>) -> Result<Tensor> {
        let t = x.dim(1)?;
        if t > self.max_pos {
            candle_core::bail!("lm: sequence length {t} exceeds the maximum {}", self.max_pos);
        }
        let mut x = x.clone();
        for (i, layer) in self.layers.iter().enumerate() {
            x = layer.forward_cached(&x, train, cache.as_deref_mut().map(|c| (c, i)))?;
        }
        Ok(x)
    }

    /// One token per sample at positions `pos`: [B, 1, D] -> [B, 1, D] (before the final norm).
    pub fn decode_step(&self, x: &Tensor, cache: &mut KvCache, pos: &[usize]) -> Result<Tensor> {
        let mut x = x.clone();
        for (i, layer) in self.layers.iter().enumerate() {
            x = layer.decode_step(&x, cache, i, pos)?;
        }
        Ok(x)
    }

    /// Final RMSNorm. [.., D] -> [.., D]
    pub fn final_norm(&self, x: &Tensor) -> Result<Tensor> {
        self.norm.forward(x)
    }

    /// An empty cache sized for this LM.
    pub fn new_cache(&self, batch: usize, capacity: usize) -> KvCache {
        KvCache::new(self.layers.len(), batch, self.heads, self.head_dim, capacity)
    }
}
