//! A checkpoint directory is self-contained, so evaluation and fine-tuning need nothing else:
//! `model.safetensors` (names = module paths), `optimizer.safetensors` (AdamW moments),
//! `state.json` (step, optimizer step, stream position, whether a stop wrote it), `model_config.json`, `tokenizer.json`,
//! `action_stats.json` (q01 / q99) and `run_config.toml` (the resolved experiment config, e.g.
//! whether APA instruction formatting was on, which evaluation must reproduce).
use crate::config::Config;
use crate::rundir::{write_atomic, write_json};
use anyhow::{Context, Result};
use data::stream::StreamState;
use model::{ActionStats, ProprioStats, TextTokenizer, VlaConfig};
use serde::{Deserialize, Serialize};
use std::path::Path;

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct TrainState {
    /// Optimizer steps completed.
    pub step: usize,
    pub total_steps: usize,
    pub optimizer_t: u64,
    pub stream: StreamState,
    pub last_loss: f64,
    /// Written by a stop (SIGINT / SIGTERM, [`super::stop`]) off the `checkpoint_every` grid;
    /// the resumed run removes it at its next regular checkpoint.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub stopped: bool,
    /// sha256 of the checkpoint's `model.safetensors`, checked on every load
    /// ([`policy::weights::verify_weights`]); absent in checkpoints written before it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub weights_sha256: Option<String>,
}

/// Everything a policy needs at inference time.
pub struct PolicyFiles {
    pub model_config: VlaConfig,
    pub tokenizer: TextTokenizer,
    pub action_stats: ActionStats,
    pub run_config: Config,
    /// `proprio_stats.json`: what the proprio inputs are standardised with; absent in
    /// checkpoints trained before it existed (they were fed raw proprio, and still are).
    pub proprio_stats: Option<ProprioStats>,
}

pub fn read_json<T: for<'de> Deserialize<'de>>(path: &Path) -> Result<T> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    serde_json::from_str(&text).map_err(|e| anyhow::anyhow!("{}", json_error(path, &text, &e)))
}

/// A JSON parse error in words: JSON has no NaN or infinity, so a non-finite value shows up as
/// a bare `NaN` / `Infinity` token (written by another program) or as `null` (how serde_json
/// writes a non-finite float); both are named as what they are.
pub fn json_error(path: &Path, text: &str, e: &serde_json::Error) -> String {
    let at = text
        .lines()
        .nth(e.line().saturating_sub(1))
        .map(|l| l.chars().skip(e.column().saturating_sub(1)).collect::<String>())
        .unwrap_or_default();
    let key = text
        .lines()
        .nth(e.line().saturating_sub(1))
        .and_then(|l| l.split_once(':'))
        .map(|(k, _)| k.trim().trim_matches(|c| c == '"' || c == '{' || c == ',' || c == ' ').to_string())
        .filter(|k| !k.is_empty())
        .map(|k| format!(" (key `{k}`)"))
        .unwrap_or_default();
    let tok = at.trim_start();
    let non_finite = ["NaN", "-NaN", "Infinity", "-Infinity", "inf", "-inf", "nan"]
        .into_iter()
        .find(|t| tok.starts_with(t))
        .or_else(|| (e.to_string().contains("invalid type: null") || tok.starts_with("null")).then_some("null"));
    match non_finite {
        Some(t) => format!(
            "{} line {} column {}{key}: a non-finite value ({t}) where a finite number belongs; \
             the file was not written from finite statistics (recompute it, or retrain)",
            path.display(),
            e.line(),
            e.column()
        ),
        None => format!("parsing {}: {e}", path.display()),
    }
}

/// Writes the inference-time files into `dir`.
pub fn write_policy_files(dir: &Path, f: &PolicyFiles) -> Result<()> {
    write_json(&dir.join("model_config.json"), &f.model_config)?;
    write_atomic(&dir.join("tokenizer.json"), f.tokenizer.to_json()?.as_bytes())?;
    write_json(&dir.join("action_stats.json"), &f.action_stats)?;
    write_atomic(&dir.join("run_config.toml"), toml::to_string_pretty(&f.run_config)?.as_bytes())?;
    if let Some(p) = &f.proprio_stats {
        write_json(&dir.join(PROPRIO_STATS), p)?;
    }
    Ok(())
}

/// The checkpoint file of the proprio statistics.
pub const PROPRIO_STATS: &str = "proprio_stats.json";

/// `dir`'s proprio statistics, `None` when the checkpoint has none (trained on raw proprio).
pub fn read_proprio_stats(dir: &Path) -> Result<Option<ProprioStats>> {
    let p = dir.join(PROPRIO_STATS);
    if p.exists() {
        Ok(Some(read_json(&p)?))
    } else {
        Ok(None)
    }
}

/// Reads the inference-time files of a checkpoint directory.
pub fn read_policy_files(dir: &Path) -> Result<PolicyFiles> {
    let tok_path = dir.join("tokenizer.json");
    let tok = std::fs::read_to_string(&tok_path).with_context(|| format!("reading {}", tok_path.display()))?;
    let cfg_path = dir.join("run_config.toml");
    let run_text = std::fs::read_to_string(&cfg_path).with_context(|| format!("reading {}", cfg_path.display()))?;
    let run_config: Config = toml::from_str(&run_text).with_context(|| format!("parsing {}", cfg_path.display()))?;
    Ok(PolicyFiles {
        model_config: read_json(&dir.join("model_config.json"))?,
        tokenizer: TextTokenizer::from_json(&tok).with_context(|| format!("parsing {}", tok_path.display()))?,
        action_stats: read_json(&dir.join("action_stats.json"))?,
        run_config,
        proprio_stats: read_proprio_stats(dir)?,
    })
}
