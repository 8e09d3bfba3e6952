//! The tiny miniVLA policy in Candle (paper §3: a vision-language-action policy mapping an image
//! and an instruction to 7-DoF actions; our testbed stands in for miniVLA).
//!
//! - `graph`: the layer graph, the readable reference: `Vla` (the whole policy, its loss and
//!   parallel or greedy KV-cached decoding), the ViT over the agentview (+ optional wrist) image
//!   with its MLP projector and optional proprio token, and the Llama/Qwen-style decoder (RMSNorm,
//!   RoPE, SwiGLU, causal attention) over `[image tokens | text tokens | BOA | action tokens]`.
//! - `text`: word-level `tokenizers` tokenizer trained in-process on the instructions.
//! - `action_tokens`: OpenVLA-style 256-bin action tokenizer from q01/q99 statistics.
//! - `sequence`: the token layout `[images | proprio | text | BOA | action slots]`, defined once.
//! - `ops`: differentiable custom ops (softmax, RMSNorm, SiLU/SwiGLU, RoPE, fused attention,
//!   cross-entropy) — candle-nn 0.11's fused versions have no backward.
//! - `engine`: the training loss as one fused op on raw buffers (micro-batches across threads,
//!   hand-written backward); `Vla::loss` uses it, `Vla::loss_layers` is the layer-graph reference.
//! - `optim`: AdamW as one fused in-place pass per parameter.
//! - `checkpoint`: safetensors save/load keyed by VarBuilder paths, with shape checks.
//!
//! Parameter and FLOP counts of the presets are tabulated in `crates/model/README.md`
//! (`VlaConfig::num_params`, `VlaConfig::flops_per_sample`).

pub mod action_tokens;
pub mod batch;
pub mod checkpoint;
pub mod config;
mod engine;
pub mod error;
pub mod graph;
pub mod image;
pub mod init;
pub mod ops;
pub mod optim;
pub mod proprio;
pub mod sequence;
pub mod text;
pub mod threads;

pub use action_tokens::{median_bin, ActionStats, ActionTokenizer, ACTION_DIMS, GRIPPER_DIM, N_BINS};
pub use batch::Batch;
pub use checkpoint::{count_params, load_model, load_weights, save_weights, tensor_shapes};
pub use config::{TrainEngine, VlaConfig, VlaConfigOverrides};
pub use error::{ModelError, Result};
pub use graph::Vla;
pub use image::hwc_u8_to_tensor;
pub use init::seeded_var_builder;
pub use optim::{AdamW, AdamWConfig};
pub use proprio::ProprioStats;
pub use sequence::{SequenceLayout, ACTION_DIM, PROPRIO_DIM};
pub use text::{EncodedText, TextTokenizer};
pub use threads::{configure_threads, in_pool};
