//! The layer graph: the policy as Candle modules, one op per layer over the differentiable custom
//! ops of `crate::ops`. It is the readable reference the training engine (`crate::engine`) is
//! tested against, the path of `train.engine = "graph"` (`Vla::loss_layers`), and, with the KV
//! cache, what inference (`Vla::predict`) runs.
//!
//! - [`vla`]: `Vla`, the whole policy: prefix embeddings, the LM, the action head, the loss and
//!   decoding (parallel in one pass, or greedy KV-cached steps).
//! - [`vision`]: the ViT over the agentview (+ optional wrist) image, the MLP projector.
//! - [`lm`]: the Llama/Qwen-style decoder (token embedding, blocks, final RMSNorm).
//! - [`block`], [`attention`], [`layers`]: the pre-norm block, its self-attention, and the
//!   `Linear` / `RmsNorm` / SwiGLU `Mlp` both the ViT and the LM use.
//! - [`kv_cache`]: the per-layer key/value cache of autoregressive decoding.
//!
//! Tensor names are the VarBuilder paths the constructors push (`vision.layers.0.self_attn.
//! qkv_proj.weight`, ...), not Rust module paths, so checkpoint keys do not depend on where these
//! files live. What the graph shares with the engine and with decoding stays at the crate root:
//! `sequence` (the token layout), `batch` (the input), `config`, `image`, `checkpoint`.
pub mod attention;
pub mod block;
pub mod kv_cache;
pub mod layers;
pub mod lm;
pub mod vision;
pub mod vla;

pub use vla::Vla;
