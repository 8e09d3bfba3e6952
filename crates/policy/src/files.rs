//! A policy directory read for inference: a checkpoint `ckpt-<step>/` or a `vla export`
//! directory (`model.safetensors`, `model_config.json`, `tokenizer.json`, `action_stats.json`,
//! `proprio_stats.json` when trained with standardised proprio, `run_config.toml`), or a run
//! directory / `last` / `best` pointer that names one.
//!
//! Of the run config only what inference reproduces is read, leniently (a newer trainer's extra
//! keys do not break an older reader): `data.format_instructions` (the APA Step 3 wording, paper
//! §IV) and the `[eval]` keys of the render protocol and of chunk execution, with the trainer's
//! defaults (`train::config::EvalSection`). `vla eval` reads the full config itself.
use crate::chunking::{Execution, DEFAULT_ENSEMBLE_DECAY};
use crate::error::{PolicyError, Result};
use crate::inference::Policy;
use model::{ActionStats, ProprioStats, TextTokenizer, VlaConfig};
use serde::Deserialize;
use std::path::{Path, PathBuf};

/// The pointer files a run directory keeps.
const POINTERS: [&str; 2] = ["last", "best"];

/// The checkpoint directory `p` names: itself (it holds `model.safetensors`), a run directory's
/// `last`, or the directory a `last` / `best` pointer file names.
pub fn resolve(p: &Path) -> Result<PathBuf> {
    let read_pointer = |f: &Path| -> Result<PathBuf> {
        let name = std::fs::read_to_string(f).map_err(|error| PolicyError::Io { path: f.into(), error })?;
        let dir = f.parent().unwrap_or(Path::new(".")).join(name.trim());
        if !dir.is_dir() {
            return Err(PolicyError::Policy(format!(
                "{} points at {}, which does not exist",
                f.display(),
                dir.display()
            )));
        }
        Ok(dir)
    };
    if p.is_file() && p.file_name().and_then(|n| n.to_str()).is_some_and(|n| POINTERS.contains(&n)) {
        return read_pointer(p);
    }
    if p.join("model.safetensors").is_file() {
        return Ok(p.to_path_buf());
    }
    if p.join("last").is_file() {
        return read_pointer(&p.join("last"));
    }
    Err(PolicyError::Policy(format!(
        "{} is neither a policy directory (with model.safetensors), a run directory with a `last` pointer, nor a `last` or `best` file",
        p.display()
    )))
}

/// The run config's `[eval]` keys inference reproduces (defaults as the trainer's).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default)]
pub struct EvalKeys {
    pub fast_render: bool,
    pub lean_render: bool,
    pub image_size: Option<usize>,
    pub action_horizon: Option<usize>,
    pub ensemble: bool,
    pub ensemble_decay: f64,
    pub sticky_gripper: usize,
    pub median_decoding: bool,
}

impl Default for EvalKeys {
    fn default() -> Self {
        Self {
            fast_render: false,
            lean_render: false,
            image_size: None,
            action_horizon: None,
            ensemble: false,
            ensemble_decay: DEFAULT_ENSEMBLE_DECAY,
            sticky_gripper: 0,
            median_decoding: false,
        }
    }
}

#[derive(Debug, Clone, Default, Deserialize)]
#[serde(default)]
struct DataKeys {
    format_instructions: bool,
}

#[derive(Debug, Clone, Default, Deserialize)]
#[serde(default)]
struct RunKeys {
    data: DataKeys,
    eval: EvalKeys,
}

/// What a policy directory's run config says about inference.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Preprocessing {
    /// Prompts in the APA Step 3 form `format_original(instruction)` (paper §IV).
    pub format_instructions: bool,
    pub eval: EvalKeys,
}

impl Preprocessing {
    /// Reads the inference keys of a `run_config.toml`'s text.
    pub fn parse(text: &str, path: &Path) -> Result<Self> {
        let keys: RunKeys =
            toml::from_str(text).map_err(|e| PolicyError::Parse { path: path.into(), message: e.to_string() })?;
        Ok(Self { format_instructions: keys.data.format_instructions, eval: keys.eval })
    }

    /// The prompt an instruction becomes under this run (its APA form when the run trained so).
    pub fn prompt_text(&self, instruction: &str) -> Result<String> {
        if self.format_instructions {
            data::instruction::format_original(instruction)
                .map_err(|e| PolicyError::Input(format!("instruction {instruction:?}: {e}")))
        } else {
            Ok(instruction.to_string())
        }
    }

    /// The checkpoint's chunk execution for K = `chunk`, as `vla eval` resolves it with no flags.
    pub fn execution(&self, chunk: usize) -> Result<Execution> {
        let e = &self.eval;
        let (h, ens, m) =
            if e.ensemble { (None, true, Some(e.ensemble_decay)) } else { (e.action_horizon, false, None) };
        Ok(Execution::resolve(chunk, h, ens, m)?
            .with_sticky_gripper(e.sticky_gripper)
            .with_median_decoding(e.median_decoding))
    }

    /// The render size the policy's frames are expected at: `[eval] image_size`, else 128
    /// (`vla eval`'s default when it cannot read the training data).
    pub fn render_size(&self) -> usize {
        self.eval.image_size.unwrap_or(128)
    }
}

fn read_json<T: for<'de> Deserialize<'de>>(path: &Path) -> Result<T> {
    let text = std::fs::read_to_string(path).map_err(|error| PolicyError::Io { path: path.into(), error })?;
    serde_json::from_str(&text).map_err(|e| PolicyError::Parse { path: path.into(), message: e.to_string() })
}

/// A policy directory, loaded.
pub struct Loaded {
    pub dir: PathBuf,
    pub policy: Policy,
    pub preprocessing: Preprocessing,
}

/// Loads the policy `path` names ([`resolve`]).
pub fn load(path: &Path) -> Result<Loaded> {
    let dir = resolve(path)?;
    let cfg: VlaConfig = read_json(&dir.join("model_config.json"))?;
    let action_stats: ActionStats = read_json(&dir.join("action_stats.json"))?;
    let p = dir.join("proprio_stats.json");
    let proprio_stats: Option<ProprioStats> = if p.exists() { Some(read_json(&p)?) } else { None };
    let tok_path = dir.join("tokenizer.json");
    let tok = std::fs::read_to_string(&tok_path).map_err(|error| PolicyError::Io { path: tok_path.clone(), error })?;
    let tokenizer = TextTokenizer::from_json(&tok)
        .map_err(|e| PolicyError::Parse { path: tok_path.clone(), message: e.to_string() })?;
    let run_path = dir.join("run_config.toml");
    let run_text =
        std::fs::read_to_string(&run_path).map_err(|error| PolicyError::Io { path: run_path.clone(), error })?;
    let preprocessing = Preprocessing::parse(&run_text, &run_path)?;
    crate::weights::verify_weights(&dir)?;
    let policy = Policy::new(cfg, &dir.join(crate::weights::WEIGHTS), action_stats, proprio_stats, tokenizer)?;
    Ok(Loaded { dir, policy, preprocessing })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_inference_keys_are_read_leniently_with_the_trainers_defaults() {
        let p = Path::new("run_config.toml");
        let d = Preprocessing::parse("[model]\npreset = \"tiny\"\n", p).unwrap();
        assert_eq!(d, Preprocessing::default());
        assert_eq!(d.render_size(), 128);
        let e = d.execution(8).unwrap();
        assert_eq!((e.action_horizon, e.median_decoding, e.sticky_gripper), (Some(8), false, None));
        let t = "[data]\nformat_instructions = true\nroot = \"x\"\n[eval]\nimage_size = 64\nmedian_decoding = true\naction_horizon = 4\nsticky_gripper = 3\n";
        let c = Preprocessing::parse(t, p).unwrap();
        assert!(c.format_instructions && c.render_size() == 64);
        let e = c.execution(8).unwrap();
        assert_eq!((e.action_horizon, e.median_decoding, e.sticky_gripper), (Some(4), true, Some(3)));
        let ens = Preprocessing::parse("[eval]\nensemble = true\nensemble_decay = 0.5\n", p).unwrap();
        assert_eq!(ens.execution(8).unwrap().ensemble_decay, Some(0.5));
        assert!(Preprocessing::parse("[eval]\naction_horizon = 9\n", p).unwrap().execution(8).is_err());
        let bad = Preprocessing::parse("[eval]\nfast_render = 3\n", p).unwrap_err().to_string();
        assert!(bad.contains("run_config.toml") && bad.contains("fast_render"), "{bad}");
        let instr = data::tasks::CORE_TASKS[3].task.instruction;
        assert!(c.prompt_text(instr).unwrap().starts_with("approach the ketchup then"));
        assert_eq!(d.prompt_text(instr).unwrap(), instr);
    }

    #[test]
    fn paths_resolve_to_a_checkpoint_directory_or_are_refused_by_name() {
        let root = tempfile::tempdir().unwrap();
        let ck = root.path().join("ckpt-5");
        std::fs::create_dir(&ck).unwrap();
        std::fs::write(ck.join("model.safetensors"), b"").unwrap();
        std::fs::write(root.path().join("last"), "ckpt-5\n").unwrap();
        assert_eq!(resolve(&ck).unwrap(), ck);
        assert_eq!(resolve(root.path()).unwrap(), ck);
        assert_eq!(resolve(&root.path().join("last")).unwrap(), ck);
        let e = resolve(&root.path().join("nothing")).unwrap_err().to_string();
        assert!(e.contains("nothing") && e.contains("model.safetensors"), "{e}");
        assert!(load(&root.path().join("nothing")).is_err());
        let e = load(&ck).err().unwrap().to_string();
        assert!(e.contains("model_config.json"), "{e}");
    }
}
