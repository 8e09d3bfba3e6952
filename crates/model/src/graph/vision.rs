//! The vision encoder: a small ViT over the agentview image (and optionally the wrist image,
//! sharing weights and distinguished by a learned camera embedding). Patches are embedded by a
//! linear layer, get learned position embeddings, pass bidirectional pre-norm transformer blocks
//! (same block as the LM, no RoPE), and a two-layer SiLU MLP projector maps them to the LM width
//! (the Prismatic/miniVLA "MLP projector" design).

use super::block::Block;
use super::layers::{linear, BlockConfig, RmsNorm, INIT_STD};
use crate::config::VlaConfig;
use crate::ops::silu::silu;
use candle_core::{Module, ModuleT, Result, Tensor};
use candle_nn::{Init, Linear, VarBuilder};

#[derive(Debug, Clone)]
pub struct VisionEncoder {
    pub(crate) patch_embed: Linear,
    pub(crate) pos_embed: Tensor,
    pub(crate) camera_embed: Option<Tensor>,
    pub(crate) layers: Vec<Block>,
    pub(crate) norm: RmsNorm,
    width: usize,
    patches: usize,
}

impl VisionEncoder {
    pub fn new(cfg: &VlaConfig, vb: VarBuilder) -> Result<Self> {
        let w = cfg.vision_width;
        let n = cfg.patches_per_image();
        let block_cfg = BlockConfig {
            width: w,
            heads: cfg.vision_heads,
            mlp_hidden: cfg.vision_mlp,
            causal: false,
            eps: cfg.norm_eps,
            dropout: cfg.dropout,
            fused_attention: cfg.fused_attention,
            out_std: INIT_STD / (2.0 * cfg.vision_layers.max(1) as f64).sqrt(),
        };
        let init = Init::Randn { mean: 0.0, stdev: INIT_STD };
        let pd = 3 * cfg.patch_size * cfg.patch_size;
        Ok(Self {
            patch_embed: linear(pd, w, true, INIT_STD, vb.pp("patch_embed"))?,
            pos_embed: vb.get_with_hints((n, w), "pos_embed", init)?,
            camera_embed: if cfg.use_wrist { Some(vb.get_with_hints((2, w), "camera_embed", init)?) } else { None },
            layers: (0..cfg.vision_layers)
                .map(|i| Block::new(&block_cfg, None, vb.pp(format!("layers.{i}"))))
                .collect::<Result<_>>()?,
            norm: RmsNorm::new(w, cfg.norm_eps, vb.pp("norm"))?,
            width: w,
            patches: n,
        })
    }

    pub fn patches(&self) -> usize {
        self.patches
    }
}

impl ModuleT for VisionEncoder {
    /// Patches [B * cams, N, 3p^2] (rows ordered (sample, camera)) -> features [B * cams, N, Dv].
    fn forward_t(&self, patches: &Tensor, train: bool) -> Result<Tensor> {
        let (rows, n, _) = patches.dims3()?;
        let mut x = self.patch_embed.forward(patches)?.broadcast_add(&self.pos_embed)?; // [R, N, Dv]
        if let Some(cam) = &self.camera_embed {
            let b = rows / 2;
            x = x
                .reshape((b, 2, n, self.width))?
                .broadcast_add(&cam.reshape((1, 2, 1, self.width))?)?
                .reshape((rows, n, self.width))?;
        }
        for layer in &self.layers {
            x = layer.forward_t(&x, train)?;
        }
        self.norm.forward(&x)
    }
}

/// `fc2(silu(fc1(x)))`: vision width -> LM width.
#[derive(Debug, Clone)]
pub struct Projector {
    pub(crate) fc1: Linear,
    pub(crate) fc2: Linear,
}

impl Projector {
    pub fn new(cfg: &VlaConfig, vb: VarBuilder) -> Result<Self> {
        Ok(Self {
            fc1: linear(cfg.vision_width, cfg.width, true, INIT_STD, vb.pp("fc1"))?,
            fc2: linear(cfg.width, cfg.width, true, INIT_STD, vb.pp("fc2"))?,
        })
    }
}

impl Module for Projector {
    /// [.., Dv] -> [.., D]
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        self.fc2.forward(&silu(&self.fc1.forward(x)?)?)
    }
}
