//! Pre-norm transformer block (Llama/Qwen layout): `x + attn(norm(x))`, then `h + mlp(norm(h))`,
//! with optional dropout on both residual branches when training.

use super::attention::Attention;
use super::kv_cache::KvCache;
use super::layers::{BlockConfig, Mlp, RmsNorm};
use crate::ops::rope::RopeTable;
use candle_core::{Module, ModuleT, Result, Tensor};
use candle_nn::VarBuilder;
use std::sync::Arc;

#[derive(Debug, Clone)]
pub struct Block {
    pub(crate) input_layernorm: RmsNorm,
    pub(crate) self_attn: Attention,
    pub(crate) post_attention_layernorm: RmsNorm,
    pub(crate) mlp: Mlp,
    dropout: f32,
}

fn dropout(x: Tensor, p: f32, train: bool) -> Result<Tensor> {
    if train && p > 0.0 {
        candle_nn::ops::dropout(&x, p)
    } else {
        Ok(x)
    }
}

impl Block {
    pub fn new(cfg: &BlockConfig, rope: Option<Arc<RopeTable>>, vb: VarBuilder) -> Result<Self> {
        Ok(Self {
            input_layernorm: RmsNorm::new(cfg.width, cfg.eps, vb.pp("input_layernorm"))?,
            self_attn: Attention::new(cfg, rope, vb.pp("self_attn"))?,
            post_attention_layernorm: RmsNorm::new(cfg.width, cfg.eps, vb.pp("post_attention_layernorm"))?,
            mlp: Mlp::new(cfg, vb.pp("mlp"))?,
            dropout: cfg.dropout,
        })
    }

    /// [B, T, D] -> [B, T, D]; fills `cache` (prefill) when given.
    pub fn forward_cached(&self, x: &Tensor, train: bool, cache: Option<(&mut KvCache, usize)>) -> Result<Tensor> {
        let a = self.self_attn.forward_cached(&self.input_layernorm.forward(x)?, cache)?;
        let h = (x + dropout(a, self.dropout, train)?)?;
        let m = self.mlp.forward(&self.post_attention_layernorm.forward(&h)?)?;
        h + dropout(m, self.dropout, train)?
    }

    /// One token per sample through the block using the KV cache. [B, 1, D] -> [B, 1, D]
    pub fn decode_step(&self, x: &Tensor, cache: &mut KvCache, layer: usize, pos: &[usize]) -> Result<Tensor> {
        let a = self.self_attn.decode_step(&self.input_layernorm.forward(x)?, cache, layer, pos)?;
        let h = (x + a)?;
        &h + self.mlp.forward(&self.post_attention_layernorm.forward(&h)?)?
    }
}

impl ModuleT for Block {
    fn forward_t(&self, x: &Tensor, train: bool) -> Result<Tensor> {
        self.forward_cached(x, train, None)
    }
}
