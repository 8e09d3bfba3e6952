//! Experiment configuration: the TOML file users write (`train --config configs/apa.toml`), read
//! into serde structs that reject unknown keys, with `--set section.key=value` overrides applied to
//! the TOML tree before parsing, then validated into [`Config`] before any work starts.
//!
//! Sections: `[model]` (policy preset), `[data]` (which demonstrations, which stream — paper §III-B,
//! §III-C Eq. 2, §IV), `[optim]` (AdamW and the schedule), `[train]` (steps, batch, seed, run
//! directory, fine-tuning) and `[eval]` (closed-loop defaults for `vla eval`).
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use thiserror::Error;

mod apa;
mod checks;
mod eval;
pub use apa::{ApaCut, ApaSection};
pub use eval::EvalSection;

#[derive(Debug, Error)]
pub enum ConfigError {
    #[error("cannot read config {path}: {source}")]
    Read { path: PathBuf, source: std::io::Error },
    #[error("config {path}: {message}")]
    Parse { path: PathBuf, message: String },
    #[error("--set {arg}: {message}")]
    Override { arg: String, message: String },
    #[error("config {path}: {field}: {message}")]
    Invalid { path: PathBuf, field: String, message: String },
}

/// `[model]`: a preset (`tiny` / `small`) plus optional per-field overrides (model crate).
pub type ModelSection = model::VlaConfigOverrides;

#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum StreamKind {
    /// Every frame of every kept demo once per epoch, shuffled.
    Natural,
    /// Paper Eq. 2: task j with p_j ∝ n_j^q, then a demo and a frame uniformly.
    Resample,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct DataSection {
    /// Directory with one LIBERO HDF5 file per task (`vla datagen --out`), or official LIBERO files.
    pub root: PathBuf,
    /// Task set: `core`, `pretrain`, `core:1,4`, or `suite/name` lists.
    pub tasks: String,
    /// Demos kept per task: `full`, `lt`, `lt-shuffled`, or explicit counts like `"46,28,19"`
    /// (a number or an array of numbers is accepted too).
    #[serde(deserialize_with = "counts_spec")]
    pub counts: String,
    /// Seed of the per-task random subset (LT construction).
    pub subset_seed: u64,
    pub stream: StreamKind,
    /// Re-sampling exponent q ∈ [0, 1] (only for `stream = "resample"`).
    pub q: f64,
    /// Directory of APA-augmented demos (`vla augment --out`); none = no augmentation.
    pub augmented: Option<PathBuf>,
    /// APA Step 3: rewrite original instructions as "approach the X then ... and ...".
    pub format_instructions: bool,
    /// Where the samples of an augmented (approach-only) demo start: `"pad"` (every frame, chunks
    /// past the segment's end repeat its last action: the paper's recipe) or `"inside"` (only
    /// frames whose whole action chunk lies inside the segment; data::chunk_starts says why).
    pub augmented_chunks: data::chunk_starts::AugmentedChunks,
    /// Loader threads decoding frames ahead of the training step. They idle once `prefetch`
    /// batches are ready, so decoding costs training roughly 1/(loader/training ratio) of the CPU.
    pub loader_threads: usize,
    /// Batches decoded ahead (bounds the loader's memory).
    pub prefetch: usize,
    /// Training augmentation, random shift (DrQ / robomimic / LIBERO's baselines): each frame at
    /// model size is padded by this many pixels with its edge pixels and cropped back at a random
    /// offset, independently per camera. LIBERO's baselines use 4 at 128 px; 0 = off. Not scaled
    /// with the image size.
    pub augment_shift_px: usize,
    /// Training augmentation, colour jitter: brightness and contrast factors drawn from
    /// [1 - j, 1 + j] per frame and camera (e.g. 0.2); 0 = off.
    pub augment_color_jitter: f64,
    /// Demos per task held out of the selection for the validation loss (0 = none, the paper's
    /// setting). Drawn with a seed derived from `subset_seed`; listed in `dataset_spec.json`.
    pub val_demos: usize,
    /// At most this many validation frames are scored (every k-th frame of the held-out demos).
    pub val_max_frames: usize,
    /// When `root` is a LeRobot v3.0 dataset (it has `meta/info.json`): which of its features
    /// are the agentview / wrist cameras, the 8-d state and the 7-d action, and whether frames
    /// need a 180-degree turn. Unset keys take the defaults that fit the published LIBERO
    /// datasets (crates/data/src/lerobot/mapping.rs); ignored for HDF5 roots.
    pub lerobot: data::lerobot::Mapping,
}

impl Default for DataSection {
    fn default() -> Self {
        Self {
            root: PathBuf::from("data/libero_core_full"),
            tasks: "core".into(),
            counts: "full".into(),
            subset_seed: 0,
            stream: StreamKind::Natural,
            q: 1.0,
            augmented: None,
            format_instructions: false,
            augmented_chunks: data::chunk_starts::AugmentedChunks::Pad,
            loader_threads: 2,
            prefetch: 4,
            augment_shift_px: 0,
            augment_color_jitter: 0.0,
            val_demos: 0,
            val_max_frames: 256,
            lerobot: data::lerobot::Mapping::default(),
        }
    }
}

/// `counts` as a string, a single number, or an array of numbers.
fn counts_spec<'de, D: serde::Deserializer<'de>>(d: D) -> Result<String, D::Error> {
    #[derive(Deserialize)]
    #[serde(untagged)]
    enum Spec {
        Text(String),
        One(u64),
        Many(Vec<u64>),
    }
    Ok(match Spec::deserialize(d)? {
        Spec::Text(s) => s,
        Spec::One(n) => n.to_string(),
        Spec::Many(v) => v.iter().map(u64::to_string).collect::<Vec<_>>().join(","),
    })
}

#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum Schedule {
    Constant,
    Cosine,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct OptimSection {
    pub lr: f64,
    pub min_lr: f64,
    pub weight_decay: f64,
    pub beta1: f64,
    pub beta2: f64,
    pub eps: f64,
    pub warmup_steps: usize,
    pub schedule: Schedule,
    /// Clip the global gradient norm to this value (0 = off).
    pub grad_clip: f64,
}

impl Default for OptimSection {
    fn default() -> Self {
        Self {
            lr: 3e-4,
            min_lr: 3e-5,
            weight_decay: 0.01,
            beta1: 0.9,
            beta2: 0.95,
            eps: 1e-8,
            warmup_steps: 100,
            schedule: Schedule::Cosine,
            grad_clip: 1.0,
        }
    }
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct TrainSection {
    /// Run directory (checkpoints, metrics.jsonl, resolved config).
    pub out: PathBuf,
    /// Train for this many epochs of the stream...
    pub epochs: Option<usize>,
    /// ...or this many optimizer steps (takes precedence when both are set, e.g. by an override).
    /// Neither has a default: a default `steps` would silently override every config's
    /// `epochs`.
    pub steps: Option<usize>,
    pub batch_size: usize,
    pub seed: u64,
    pub log_every: usize,
    pub checkpoint_every: usize,
    /// Checkpoints kept in the run directory (the newest ones, plus the one `best` names); older
    /// ones are removed as new ones are written. `vla select --last N` needs N of them. May change
    /// on `--resume`.
    pub keep_checkpoints: usize,
    /// Fine-tune from this checkpoint (weights only; fresh optimizer), e.g. "runs/pretrain/last".
    pub init_from: Option<PathBuf>,
    /// Validation loss every this many steps and at the last step (with `data.val_demos`);
    /// unset = at every checkpoint (`checkpoint_every`).
    pub val_every: Option<usize>,
    /// What computes the loss and its gradient: `fused` (the training engine, one op with
    /// hand-written backward passes) or `graph` (the Candle layer graph that inference runs, the
    /// readable reference). Same loss and gradients; `fused` is about 1.4x faster.
    pub engine: model::TrainEngine,
}

impl Default for TrainSection {
    fn default() -> Self {
        Self {
            out: PathBuf::from("runs/default"),
            epochs: None,
            steps: None,
            batch_size: 32,
            seed: 0,
            log_every: 10,
            checkpoint_every: 500,
            keep_checkpoints: 3,
            init_from: None,
            val_every: None,
            engine: model::TrainEngine::Fused,
        }
    }
}

/// The whole file. Every section is optional and every key has a default.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, Default)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    pub model: ModelSection,
    pub data: DataSection,
    pub optim: OptimSection,
    pub train: TrainSection,
    pub eval: EvalSection,
    pub apa: ApaSection,
}

/// The right-hand side of a `--set KEY=VALUE`, parsed as TOML (numbers, booleans, arrays,
/// quoted strings); anything that does not parse is taken as a bare string.
pub fn override_value(value: &str) -> toml::Value {
    match toml::from_str::<toml::Table>(&format!("v = {value}")) {
        Ok(mut t) => t.remove("v").unwrap_or_else(|| toml::Value::String(value.to_string())),
        Err(_) => toml::Value::String(value.to_string()),
    }
}

/// Applies `section.key=value` to a TOML tree, the value read by [`override_value`].
pub fn apply_override(doc: &mut toml::Table, arg: &str) -> Result<(), ConfigError> {
    let err = |m: &str| ConfigError::Override { arg: arg.to_string(), message: m.to_string() };
    let (key, value) = arg.split_once('=').ok_or_else(|| err("expected section.key=value"))?;
    let (section, field) =
        key.trim().split_once('.').ok_or_else(|| err("the key must be section.key, e.g. train.steps"))?;
    let parsed = override_value(value.trim());
    let sec = doc.entry(section.to_string()).or_insert_with(|| toml::Value::Table(toml::Table::new()));
    let table = sec.as_table_mut().ok_or_else(|| err(&format!("{section} is not a section")))?;
    table.insert(field.to_string(), parsed);
    Ok(())
}

impl Config {
    /// Reads a config file, applies overrides, and validates it.
    pub fn load(path: &Path, overrides: &[String]) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read { path: path.into(), source })?;
        Self::from_toml_str(&text, path, overrides)
    }

    pub fn from_toml_str(text: &str, path: &Path, overrides: &[String]) -> Result<Self, ConfigError> {
        let perr = |message: String| ConfigError::Parse { path: path.into(), message };
        let mut doc: toml::Table = toml::from_str(text).map_err(|e| perr(e.to_string()))?;
        for o in overrides {
            apply_override(&mut doc, o)?;
        }
        let cfg: Config = doc.try_into().map_err(|e: toml::de::Error| perr(e.to_string()))?;
        cfg.validate(path)?;
        Ok(cfg)
    }

    /// Checks values serde cannot: ranges, mutually dependent keys, existing paths; section by
    /// section (`config/checks.rs`), the first problem named with its field.
    pub fn validate(&self, path: &Path) -> Result<(), ConfigError> {
        let checked = self.model_image_size().and_then(|image_size| {
            self.train.check()?;
            self.optim.check()?;
            self.data.check(image_size)?;
            self.apa.check()?;
            self.eval.check()
        });
        checked.map_err(|(field, message)| ConfigError::Invalid { path: path.into(), field: field.into(), message })
    }
}

#[cfg(test)]
mod tests;
