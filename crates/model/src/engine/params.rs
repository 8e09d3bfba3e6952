//! Where every parameter of a `Vla` sits in the flat parameter vector the training engine works on.
//!
//! The engine's loss op takes one tensor, the concatenation of all parameters (each flattened) in
//! the order this collector visits them; its backward returns one gradient of the same layout, and
//! Candle's `cat` / `reshape` backward hands each variable its slice. The offsets below index both.

use crate::graph::block::Block;
use crate::graph::layers::RmsNorm;
use crate::graph::Vla;
use candle_core::{bail, Result, Tensor};

/// A linear layer: weight `[out, inp]` (Candle's layout, `y = x W^T + b`) and optional bias.
#[derive(Debug, Clone, Copy)]
pub(crate) struct LinearP {
    pub w: usize,
    pub b: Option<usize>,
    pub out: usize,
    pub inp: usize,
}

impl LinearP {
    /// Offset of the bias; `ParamLayout::of` checks that every layer the engine reads a bias of
    /// has one, so this is only called on such layers.
    pub fn bias(&self) -> usize {
        self.b.unwrap_or(usize::MAX)
    }
}

/// One pre-norm transformer block (sizes and parameter offsets).
#[derive(Debug, Clone, Copy)]
pub(crate) struct BlockP {
    pub ln1: usize,
    pub qkv: LinearP,
    pub o: LinearP,
    pub ln2: usize,
    pub gu: LinearP,
    pub down: LinearP,
    pub width: usize,
    pub heads: usize,
    pub hidden: usize,
    pub causal: bool,
    pub eps: f32,
}

/// Offsets of every parameter of the model in the flat vector, plus the tensors in that order.
#[derive(Debug, Clone)]
pub(crate) struct ParamLayout {
    pub patch: LinearP,
    pub pos: usize,
    pub cam: Option<usize>,
    pub vblocks: Vec<BlockP>,
    pub vnorm: usize,
    pub fc1: LinearP,
    pub fc2: LinearP,
    pub proprio: Option<LinearP>,
    pub embed: usize,
    pub lblocks: Vec<BlockP>,
    pub lnorm: usize,
    pub head: LinearP,
    pub total: usize,
}

/// Visits tensors, assigning consecutive offsets.
struct Collector {
    tensors: Vec<Tensor>,
    next: usize,
}

impl Collector {
    fn tensor(&mut self, t: &Tensor, dims: &[usize], what: &str) -> Result<usize> {
        if t.dims() != dims || t.dtype() != candle_core::DType::F32 {
            bail!("training engine: {what} is {:?} {:?}, expected f32 {dims:?}", t.dtype(), t.dims());
        }
        let off = self.next;
        self.next += t.elem_count();
        self.tensors.push(t.clone());
        Ok(off)
    }

    fn linear(&mut self, l: &candle_nn::Linear, what: &str) -> Result<LinearP> {
        let (out, inp) = l.weight().dims2()?;
        let w = self.tensor(l.weight(), &[out, inp], what)?;
        let b = match l.bias() {
            Some(b) => Some(self.tensor(b, &[out], what)?),
            None => None,
        };
        Ok(LinearP { w, b, out, inp })
    }

    fn norm(&mut self, n: &RmsNorm, width: usize, what: &str) -> Result<usize> {
        self.tensor(&n.weight, &[width], what)
    }

    fn block(&mut self, b: &Block, width: usize, hidden: usize, eps: f32) -> Result<BlockP> {
        let ln1 = self.norm(&b.input_layernorm, width, "input_layernorm")?;
        let qkv = self.linear(&b.self_attn.qkv_proj, "qkv_proj")?;
        let o = self.linear(&b.self_attn.o_proj, "o_proj")?;
        let ln2 = self.norm(&b.post_attention_layernorm, width, "post_attention_layernorm")?;
        let gu = self.linear(&b.mlp.gate_up_proj, "gate_up_proj")?;
        let down = self.linear(&b.mlp.down_proj, "down_proj")?;
        if qkv.out != 3 * width || o.out != width || gu.out != 2 * hidden || down.inp != hidden {
            bail!("training engine: unexpected block shapes (width {width}, hidden {hidden})");
        }
        let (heads, causal) = (b.self_attn.heads, b.self_attn.causal);
        Ok(BlockP { ln1, qkv, o, ln2, gu, down, width, heads, hidden, causal, eps })
    }
}

impl ParamLayout {
    /// The layout of `vla` and its parameter tensors in flat order.
    pub fn of(vla: &Vla) -> Result<(Self, Vec<Tensor>)> {
        let cfg = vla.config();
        let mut c = Collector { tensors: Vec::new(), next: 0 };
        let (vw, d, eps) = (cfg.vision_width, cfg.width, cfg.norm_eps);
        let v = &vla.vision;
        let patch = c.linear(&v.patch_embed, "vision.patch_embed")?;
        let pos = c.tensor(&v.pos_embed, &[cfg.patches_per_image(), vw], "vision.pos_embed")?;
        let cam = match &v.camera_embed {
            Some(t) => Some(c.tensor(t, &[2, vw], "vision.camera_embed")?),
            None => None,
        };
        let vblocks = v.layers.iter().map(|b| c.block(b, vw, cfg.vision_mlp, eps)).collect::<Result<Vec<_>>>()?;
        let vnorm = c.norm(&v.norm, vw, "vision.norm")?;
        let fc1 = c.linear(&vla.projector.fc1, "projector.fc1")?;
        let fc2 = c.linear(&vla.projector.fc2, "projector.fc2")?;
        let proprio = match &vla.proprio {
            Some(l) => Some(c.linear(l, "proprio")?),
            None => None,
        };
        let embed = c.tensor(vla.lm.embed_tokens.embeddings(), &[cfg.lm_vocab_size(), d], "lm.embed_tokens")?;
        let lblocks = vla.lm.layers.iter().map(|b| c.block(b, d, cfg.mlp_hidden, eps)).collect::<Result<Vec<_>>>()?;
        let lnorm = c.norm(&vla.lm.norm, d, "lm.norm")?;
        let head = c.linear(&vla.action_head, "action_head")?;
        let biased =
            [("patch_embed", patch), ("fc1", fc1), ("fc2", fc2)].into_iter().chain(proprio.map(|p| ("proprio", p)));
        for (what, l) in biased {
            if l.b.is_none() {
                bail!("training engine: {what} has no bias");
            }
        }
        if head.b.is_some() || head.out != crate::action_tokens::N_BINS {
            bail!(
                "training engine: the action head must be a bias-free linear layer to {} bins",
                crate::action_tokens::N_BINS
            );
        }
        let layout =
            Self { patch, pos, cam, vblocks, vnorm, fc1, fc2, proprio, embed, lblocks, lnorm, head, total: c.next };
        Ok((layout, c.tensors))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{count_params, seeded_var_builder, VlaConfig};

    #[test]
    fn layout_covers_every_parameter_once() {
        let cfg = VlaConfig { use_wrist: true, use_proprio: true, ..VlaConfig::tiny() };
        let vm = candle_nn::VarMap::new();
        let vla = Vla::new(&cfg, seeded_var_builder(&vm, 0)).unwrap();
        let (layout, tensors) = ParamLayout::of(&vla).unwrap();
        assert_eq!(layout.total, count_params(&vm));
        assert_eq!(tensors.len(), vm.all_vars().len());
        let ids: std::collections::HashSet<_> = tensors.iter().map(|t| t.id()).collect();
        assert_eq!(ids.len(), tensors.len(), "a tensor was visited twice");
        assert_eq!(layout.head.w + 256 * cfg.width, layout.total);
    }
}
