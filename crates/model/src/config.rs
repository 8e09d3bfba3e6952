//! `VlaConfig`: every size of the policy, the `tiny` / `small` presets, TOML-style overrides,
//! validation, and the analytic parameter / FLOP counts reported in the crate README.
//!
//! The token sequence the LM sees is defined once in `sequence.rs`: `[agentview patches | wrist
//! patches? | proprio? | text | BOA | K x 7 - 1 action slots]` (paper §III-A, a miniVLA-style
//! discrete-action policy, with ACT / OpenVLA-OFT action chunks).
//!
//! Presets say what they are for: `tiny` (CI-sized, 64 px, one camera, single step), `small`
//! (the same single-step design at a few million parameters, for the speed benchmark) and
//! `libero128`, the experiment preset (128 px, agentview + wrist, proprio, 8-action chunks
//! decoded in parallel) that every paper config uses.

use crate::error::{ModelError, Result};
use crate::sequence::{SequenceLayout, N_BINS, PROPRIO_DIM};
use serde::{Deserialize, Serialize};

fn one() -> usize {
    1
}

/// All hyper-parameters of the policy. Serialised next to every checkpoint by the trainer.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VlaConfig {
    /// Side of the square input images, pixels.
    pub image_size: usize,
    /// Side of a square ViT patch, pixels (`image_size` must be a multiple).
    pub patch_size: usize,
    /// ViT hidden width.
    pub vision_width: usize,
    /// ViT transformer blocks.
    pub vision_layers: usize,
    /// ViT attention heads.
    pub vision_heads: usize,
    /// ViT SwiGLU hidden width.
    pub vision_mlp: usize,
    /// Encode the wrist camera too (same ViT, its own camera embedding), adding one image's tokens.
    pub use_wrist: bool,
    /// Add one proprioception token (`PROPRIO_DIM` floats through a linear layer).
    pub use_proprio: bool,
    /// LM hidden width.
    pub width: usize,
    /// LM decoder blocks.
    pub layers: usize,
    /// LM attention heads.
    pub heads: usize,
    /// LM SwiGLU hidden width.
    pub mlp_hidden: usize,
    /// Rows of the text part of the token embedding; must be >= the tokenizer's `vocab_size()`.
    pub text_vocab_size: usize,
    /// Longest text (in tokens) the model accepts; sizes the RoPE table.
    pub max_text_len: usize,
    /// RoPE base frequency.
    pub rope_theta: f32,
    /// RMSNorm epsilon.
    pub norm_eps: f32,
    /// Dropout on the embedded sequence and on every residual branch when training.
    pub dropout: f32,
    /// Actions predicted per observation (K; the paper's single-step head is 1). Absent from
    /// configs written before chunks existed, which were single-step.
    #[serde(default = "one")]
    pub chunk: usize,
    /// Decode the K x 7 action tokens in one pass from learned query slots (OFT-style) instead
    /// of autoregressively from teacher-forced tokens (see `sequence.rs`).
    #[serde(default)]
    pub parallel_decoding: bool,
    /// The layer graph's attention kernel (inference, and training with
    /// [`TrainEngine::Graph`]): the fused kernel (`ops::attention`), or with `false` the composed
    /// path (head split + matmul + custom softmax), kept as a cross-check. It does not choose
    /// the training engine; that is [`TrainEngine`], `train.engine` in a run config.
    pub fused_attention: bool,
}

/// What computes the training loss and its gradient (`train.engine` in a run config). Both give
/// the same loss and gradients (tested); inference always runs the layer graph.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TrainEngine {
    /// The training engine (`crate::engine`): the whole loss as one op on raw buffers with
    /// hand-written backward passes, the forward pass computing the gradient.
    #[default]
    Fused,
    /// The Candle layer graph (`crate::graph`, `Vla::loss_layers`): one op per layer, the
    /// readable reference.
    Graph,
}

impl std::fmt::Display for TrainEngine {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            TrainEngine::Fused => "fused",
            TrainEngine::Graph => "graph",
        })
    }
}

impl VlaConfig {
    /// CI-sized preset (< 1M parameters): 64 px, patch 8 (64 tokens), LM width 128, 4 layers.
    pub fn tiny() -> Self {
        Self {
            image_size: 64,
            patch_size: 8,
            vision_width: 64,
            vision_layers: 2,
            vision_heads: 2,
            vision_mlp: 128,
            use_wrist: false,
            use_proprio: false,
            width: 128,
            layers: 4,
            heads: 4,
            mlp_hidden: 256,
            text_vocab_size: 256,
            max_text_len: 32,
            rope_theta: 10_000.0,
            norm_eps: 1e-5,
            dropout: 0.0,
            chunk: 1,
            parallel_decoding: false,
            fused_attention: true,
        }
    }

    /// The experiment preset: 128 px frames (as LIBERO's baselines and BAKU), patch 16 (64
    /// tokens per camera), agentview + wrist camera, proprio token, chunks of 8 actions decoded
    /// in parallel; the `tiny` widths, so that a FULL run fits a few CPU hours.
    pub fn libero128() -> Self {
        Self {
            image_size: 128,
            patch_size: 16,
            use_wrist: true,
            use_proprio: true,
            chunk: 8,
            parallel_decoding: true,
            dropout: 0.1,
            ..Self::tiny()
        }
    }

    /// Preset of a few million parameters: 128 px, patch 16 (64 tokens), width 256, 6 layers.
    pub fn small() -> Self {
        Self {
            image_size: 128,
            patch_size: 16,
            vision_width: 128,
            vision_layers: 4,
            vision_heads: 4,
            vision_mlp: 256,
            width: 256,
            layers: 6,
            heads: 8,
            mlp_hidden: 688,
            max_text_len: 48,
            ..Self::tiny()
        }
    }

    /// Every preset name.
    pub const PRESETS: [&'static str; 3] = ["tiny", "small", "libero128"];

    /// A preset by name (one of `PRESETS`).
    pub fn preset(name: &str) -> Result<Self> {
        match name {
            "tiny" => Ok(Self::tiny()),
            "small" => Ok(Self::small()),
            "libero128" => Ok(Self::libero128()),
            other => Err(ModelError::UnknownPreset(other.to_string())),
        }
    }

    /// Checks every field the model relies on; names the first bad field.
    pub fn validate(&self) -> Result<()> {
        let bad = |field: &'static str, msg: String| Err(ModelError::Config { field, msg });
        let positive = [
            ("image_size", self.image_size),
            ("patch_size", self.patch_size),
            ("vision_width", self.vision_width),
            ("vision_heads", self.vision_heads),
            ("vision_mlp", self.vision_mlp),
            ("width", self.width),
            ("layers", self.layers),
            ("heads", self.heads),
            ("mlp_hidden", self.mlp_hidden),
            ("text_vocab_size", self.text_vocab_size),
            ("max_text_len", self.max_text_len),
            ("chunk", self.chunk),
        ];
        for (field, v) in positive {
            if v == 0 {
                return bad(field, "must be > 0".into());
            }
        }
        if !self.image_size.is_multiple_of(self.patch_size) {
            return bad("patch_size", format!("{} does not divide image_size {}", self.patch_size, self.image_size));
        }
        if !self.vision_width.is_multiple_of(self.vision_heads) {
            return bad(
                "vision_heads",
                format!("{} does not divide vision_width {}", self.vision_heads, self.vision_width),
            );
        }
        if !self.width.is_multiple_of(self.heads) {
            return bad("heads", format!("{} does not divide width {}", self.heads, self.width));
        }
        if !(self.width / self.heads).is_multiple_of(2) {
            return bad("heads", format!("head dim {} must be even for RoPE", self.width / self.heads));
        }
        if !(0.0..1.0).contains(&self.dropout) {
            return bad("dropout", format!("{} is not in [0, 1)", self.dropout));
        }
        if self.rope_theta.is_nan() || self.rope_theta <= 1.0 {
            return bad("rope_theta", format!("{} must be > 1", self.rope_theta));
        }
        if self.norm_eps.is_nan() || self.norm_eps <= 0.0 {
            return bad("norm_eps", format!("{} must be > 0", self.norm_eps));
        }
        Ok(())
    }

    /// The token layout (`sequence.rs`).
    pub fn layout(&self) -> SequenceLayout {
        SequenceLayout::of(self)
    }

    /// Action tokens per sample: `chunk * 7`.
    pub fn action_tokens(&self) -> usize {
        self.layout().action_tokens()
    }

    /// Patches per image.
    pub fn patches_per_image(&self) -> usize {
        let side = self.image_size / self.patch_size;
        side * side
    }

    /// Tokens before the text: image patches (1 or 2 cameras) plus the proprio token.
    pub fn prefix_len(&self) -> usize {
        self.layout().prefix_len()
    }

    /// 1 (agentview) or 2 (agentview + wrist).
    pub fn num_cameras(&self) -> usize {
        1 + usize::from(self.use_wrist)
    }

    /// Rows of the LM token embedding: text vocab, `N_BINS` action bins, BOA, query slots.
    pub fn lm_vocab_size(&self) -> usize {
        self.layout().lm_vocab_size()
    }

    /// Longest LM sequence: prefix + text + the action rows.
    pub fn max_seq_len(&self) -> usize {
        self.layout().seq_len(self.max_text_len)
    }

    /// Number of trainable parameters (equals the VarMap's element count; tested).
    pub fn num_params(&self) -> usize {
        let (vw, fv, d) = (self.vision_width, self.vision_mlp, self.width);
        let p = self.patch_size;
        let block = |w: usize, hidden: usize| 2 * w + 4 * w * w + 3 * w * hidden;
        let vision = vw * 3 * p * p
            + vw
            + self.patches_per_image() * vw
            + if self.use_wrist { 2 * vw } else { 0 }
            + self.vision_layers * block(vw, fv)
            + vw;
        let projector = d * vw + d + d * d + d;
        let proprio = if self.use_proprio { d * PROPRIO_DIM + d } else { 0 };
        let lm = self.lm_vocab_size() * d + self.layers * block(d, self.mlp_hidden) + d + N_BINS * d;
        vision + projector + proprio + lm
    }

    /// Forward FLOPs (2 per multiply-add, matmuls and attention products only) for one sample
    /// with `text_len` text tokens; training costs about 3x this.
    pub fn flops_per_sample_at(&self, text_len: usize) -> u64 {
        let (vw, fv, d) = (self.vision_width as u64, self.vision_mlp as u64, self.width as u64);
        let np = self.patches_per_image() as u64;
        let pdim = 3 * (self.patch_size * self.patch_size) as u64;
        let block = |t: u64, w: u64, hidden: u64| 2 * t * (4 * w * w + 3 * w * hidden) + 4 * t * t * w;
        let per_image = 2 * np * pdim * vw + self.vision_layers as u64 * block(np, vw, fv) + 2 * np * (vw * d + d * d);
        let vision = per_image * self.num_cameras() as u64;
        let proprio = if self.use_proprio { 2 * PROPRIO_DIM as u64 * d } else { 0 };
        let t = self.layout().seq_len(text_len) as u64;
        let lm = self.layers as u64 * block(t, d, self.mlp_hidden as u64)
            + 2 * self.action_tokens() as u64 * d * N_BINS as u64;
        vision + proprio + lm
    }

    /// Forward FLOPs per sample at `max_text_len` text tokens (an upper bound).
    pub fn flops_per_sample(&self) -> u64 {
        self.flops_per_sample_at(self.max_text_len)
    }
}

/// The `[model]` section of a TOML run config: a preset name plus optional per-field overrides.
/// Unknown keys are rejected so that typos surface as errors.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VlaConfigOverrides {
    pub preset: Option<String>,
    pub image_size: Option<usize>,
    pub patch_size: Option<usize>,
    pub vision_width: Option<usize>,
    pub vision_layers: Option<usize>,
    pub vision_heads: Option<usize>,
    pub vision_mlp: Option<usize>,
    pub use_wrist: Option<bool>,
    pub use_proprio: Option<bool>,
    pub width: Option<usize>,
    pub layers: Option<usize>,
    pub heads: Option<usize>,
    pub mlp_hidden: Option<usize>,
    pub text_vocab_size: Option<usize>,
    pub max_text_len: Option<usize>,
    pub rope_theta: Option<f32>,
    pub norm_eps: Option<f32>,
    pub dropout: Option<f32>,
    pub chunk: Option<usize>,
    pub parallel_decoding: Option<bool>,
    /// Retired: it selected the training engine, which is now `train.engine`. Read so that a
    /// config naming it is refused with the new key (by the program that reads the config),
    /// never written.
    #[serde(default, rename = "fused_attention", skip_serializing)]
    pub retired_fused_attention: Option<bool>,
}

impl VlaConfigOverrides {
    /// The preset (default `tiny`) with every given field replaced, validated.
    pub fn resolve(&self) -> Result<VlaConfig> {
        let mut c = VlaConfig::preset(self.preset.as_deref().unwrap_or("tiny"))?;
        macro_rules! set {
            ($($f:ident),*) => { $( if let Some(v) = self.$f { c.$f = v; } )* };
        }
        set!(
            image_size,
            patch_size,
            vision_width,
            vision_layers,
            vision_heads,
            vision_mlp,
            use_wrist,
            use_proprio,
            width,
            layers,
            heads,
            mlp_hidden,
            text_vocab_size,
            max_text_len,
            rope_theta,
            norm_eps,
            dropout,
            chunk,
            parallel_decoding
        );
        c.validate()?;
        Ok(c)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_validate_and_have_the_documented_sizes() {
        let t = VlaConfig::tiny();
        t.validate().unwrap();
        assert!(t.num_params() < 1_000_000, "tiny has {} params", t.num_params());
        assert_eq!(t.patches_per_image(), 64);
        let s = VlaConfig::small();
        s.validate().unwrap();
        let n = s.num_params();
        assert!((3_000_000..=10_000_000).contains(&n), "small has {n} params");
    }

    #[test]
    fn experiment_preset_is_what_its_name_says() {
        let c = VlaConfig::libero128();
        c.validate().unwrap();
        assert_eq!((c.image_size, c.patches_per_image(), c.num_cameras()), (128, 64, 2));
        assert!(c.use_proprio && c.parallel_decoding);
        assert_eq!(c.action_tokens(), 56);
        for name in VlaConfig::PRESETS {
            VlaConfig::preset(name).unwrap().validate().unwrap();
        }
    }

    #[test]
    fn configs_without_chunk_fields_read_as_single_step() {
        let mut v = serde_json::to_value(VlaConfig::tiny()).unwrap();
        let m = v.as_object_mut().unwrap();
        m.remove("chunk");
        m.remove("parallel_decoding");
        let c: VlaConfig = serde_json::from_value(v).unwrap();
        assert_eq!((c.chunk, c.parallel_decoding), (1, false));
    }

    #[test]
    fn preset_by_name_and_unknown_name() {
        assert_eq!(VlaConfig::preset("small").unwrap(), VlaConfig::small());
        let e = VlaConfig::preset("huge").unwrap_err().to_string();
        assert!(e.contains("huge"), "{e}");
    }

    #[test]
    fn overrides_apply_and_are_validated() {
        let o: VlaConfigOverrides = serde_json::from_str(r#"{"preset":"tiny","width":64,"use_wrist":true}"#).unwrap();
        let c = o.resolve().unwrap();
        assert_eq!(c.width, 64);
        assert!(c.use_wrist);
        assert_eq!(c.layers, 4);
        let bad: VlaConfigOverrides = serde_json::from_str(r#"{"patch_size":7}"#).unwrap();
        let e = bad.resolve().unwrap_err().to_string();
        assert!(e.contains("patch_size"), "{e}");
        assert!(serde_json::from_str::<VlaConfigOverrides>(r#"{"widht":64}"#).is_err());
    }

    #[test]
    fn config_round_trips_through_json() {
        let c = VlaConfig::small();
        let s = serde_json::to_string(&c).unwrap();
        assert_eq!(serde_json::from_str::<VlaConfig>(&s).unwrap(), c);
    }

    #[test]
    fn flops_grow_with_text_and_cameras() {
        let t = VlaConfig::tiny();
        assert!(t.flops_per_sample_at(16) < t.flops_per_sample_at(32));
        let w = VlaConfig { use_wrist: true, ..VlaConfig::tiny() };
        assert!(w.flops_per_sample_at(16) > t.flops_per_sample_at(16));
    }
}
