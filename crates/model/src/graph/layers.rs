//! Building blocks shared by the ViT and the LM: an initialised `Linear`, `RmsNorm`, the SwiGLU
//! `Mlp`, and the per-block config. All use the differentiable custom ops of `ops`.

use crate::ops::{rmsnorm::rms_norm, silu::swiglu};
use candle_core::{Module, Result, Tensor};
use candle_nn::{Init, Linear, VarBuilder};

/// Standard deviation of every weight matrix at initialisation (GPT-2 / Llama practice).
pub const INIT_STD: f64 = 0.02;

/// A `candle_nn::Linear` whose weight [out, in] is N(0, std^2) and bias (if any) zero.
pub fn linear(in_dim: usize, out_dim: usize, bias: bool, std: f64, vb: VarBuilder) -> Result<Linear> {
    let w = vb.get_with_hints((out_dim, in_dim), "weight", Init::Randn { mean: 0.0, stdev: std })?;
    let b = if bias { Some(vb.get_with_hints(out_dim, "bias", Init::Const(0.0))?) } else { None };
    Ok(Linear::new(w, b))
}

/// RMSNorm with a learned scale initialised to one.
#[derive(Debug, Clone)]
pub struct RmsNorm {
    pub(crate) weight: Tensor,
    pub(crate) eps: f32,
}

impl RmsNorm {
    pub fn new(dim: usize, eps: f32, vb: VarBuilder) -> Result<Self> {
        Ok(Self { weight: vb.get_with_hints(dim, "weight", Init::Const(1.0))?, eps })
    }
}

impl Module for RmsNorm {
    /// [.., D] -> [.., D]
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        rms_norm(x, &self.weight, self.eps)
    }
}

/// Sizes of one pre-norm transformer block.
#[derive(Debug, Clone)]
pub struct BlockConfig {
    pub width: usize,
    pub heads: usize,
    pub mlp_hidden: usize,
    /// Decoder (causal) or encoder (bidirectional) attention.
    pub causal: bool,
    pub eps: f32,
    pub dropout: f32,
    pub fused_attention: bool,
    /// Std of the residual-branch output projections (o_proj, down_proj): 0.02 / sqrt(2 * layers).
    pub out_std: f64,
}

/// SwiGLU MLP: `down(silu(gate) * up)` with one fused `gate_up_proj` [2F, D].
#[derive(Debug, Clone)]
pub struct Mlp {
    pub(crate) gate_up_proj: Linear,
    pub(crate) down_proj: Linear,
}

impl Mlp {
    pub fn new(cfg: &BlockConfig, vb: VarBuilder) -> Result<Self> {
        Ok(Self {
            gate_up_proj: linear(cfg.width, 2 * cfg.mlp_hidden, false, INIT_STD, vb.pp("gate_up_proj"))?,
            down_proj: linear(cfg.mlp_hidden, cfg.width, false, cfg.out_std, vb.pp("down_proj"))?,
        })
    }
}

impl Module for Mlp {
    /// [B, T, D] -> [B, T, D]
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let gu = self.gate_up_proj.forward(x)?; // [B, T, 2F]
        self.down_proj.forward(&swiglu(&gu)?) // [B, T, F] -> [B, T, D]
    }
}
