//! `[eval]`: the closed-loop protocol a run records for `vla eval` and `vla select`, so that
//! `vla eval --checkpoint DIR --out OUT` with no other flag reproduces it: which episodes
//! (tasks, episodes, seeds, step limit, workers), how frames are rendered (render mode and size,
//! matching the training data) and how predicted action chunks are executed (horizon H, or ACT's
//! temporal ensembling, and the sticky gripper; `eval/chunking.rs`). A command-line flag always wins over the key.
use serde::{Deserialize, Serialize};

/// ACT's ensembling decay (`eval::chunking::DEFAULT_ENSEMBLE_DECAY`).
fn default_decay() -> f64 {
    0.01
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct EvalSection {
    pub tasks: String,
    pub episodes: usize,
    pub seeds: Vec<u64>,
    /// Policy steps per episode; the paper's code allows 350.
    pub max_steps: usize,
    pub workers: usize,
    /// Fast rendering. `false` also means "as the training data was rendered": `vla eval` then
    /// takes the render mode the data's `datagen-last-run.json` records.
    pub fast_render: bool,
    /// The lean render profile (fast render with the scene's second light off; implies fast
    /// render). `false` also means "as the training data was rendered", like `fast_render`.
    pub lean_render: bool,
    /// Simulator render size; unset = the training data's frame size (else 128).
    pub image_size: Option<usize>,
    /// H, actions executed per query (1..=K); unset = K, the whole chunk.
    pub action_horizon: Option<usize>,
    /// ACT temporal ensembling instead of a horizon (not with `action_horizon`).
    pub ensemble: bool,
    /// m of the ensembling weights exp(-m i); used with `ensemble`.
    pub ensemble_decay: f64,
    /// Hold the gripper command for this many steps after it switches (0 = off; SimplerEnv's
    /// sticky gripper, `eval/chunking.rs`).
    pub sticky_gripper: usize,
    /// Decode action tokens as their median bin instead of the argmax (`model::median_bin`).
    pub median_decoding: bool,
}

impl Default for EvalSection {
    fn default() -> Self {
        Self {
            tasks: "core".into(),
            episodes: 30,
            seeds: vec![0, 1, 2],
            max_steps: 350,
            workers: 2,
            fast_render: false,
            lean_render: false,
            image_size: None,
            action_horizon: None,
            ensemble: false,
            ensemble_decay: default_decay(),
            sticky_gripper: 0,
            median_decoding: false,
        }
    }
}

/// The chunk execution an evaluation asks for: `(horizon, ensemble, decay)`, the arguments of
/// `eval::chunking::Execution::resolve`.
pub type ExecutionChoice = (Option<usize>, bool, Option<f64>);

impl EvalSection {
    /// Range checks: `(field, message)` of the first bad key.
    pub fn check(&self) -> Result<(), (&'static str, String)> {
        if self.episodes == 0 || self.max_steps == 0 || self.workers == 0 {
            return Err(("eval", "episodes, max_steps and workers must be at least 1".into()));
        }
        if self.image_size.is_some_and(|s| !(8..=1024).contains(&s)) {
            return Err(("eval.image_size", format!("{:?} is outside 8..=1024", self.image_size)));
        }
        if self.action_horizon == Some(0) {
            return Err(("eval.action_horizon", "must be at least 1 (unset = the whole chunk)".into()));
        }
        if self.ensemble && self.action_horizon.is_some() {
            return Err(("eval.ensemble", "queries every step; it cannot be combined with eval.action_horizon".into()));
        }
        if !self.ensemble_decay.is_finite() {
            return Err(("eval.ensemble_decay", format!("{} is not a finite number", self.ensemble_decay)));
        }
        Ok(())
    }

    /// Merges the command line (`--action-horizon`, `--ensemble`, `--ensemble-decay`) with these
    /// keys. Either flag replaces the section's whole choice (`--action-horizon 4` turns a
    /// configured ensemble off); `--ensemble-decay` alone adjusts a configured ensemble.
    pub fn execution_choice(&self, horizon: Option<usize>, ensemble: bool, decay: Option<f64>) -> ExecutionChoice {
        if horizon.is_some() {
            (horizon, false, decay)
        } else if ensemble || self.ensemble {
            (None, true, Some(decay.unwrap_or(self.ensemble_decay)))
        } else {
            (self.action_horizon, false, decay)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn old_sections_read_with_the_new_defaults() {
        let e: EvalSection = toml::from_str("tasks = \"core:1\"\nfast_render = true\n").unwrap();
        assert_eq!((e.action_horizon, e.ensemble, e.ensemble_decay, e.image_size), (None, false, 0.01, None));
        assert!(e.check().is_ok());
        let text = toml::to_string(&EvalSection { action_horizon: Some(4), ..e }).unwrap();
        assert!(text.contains("action_horizon = 4") && text.contains("ensemble = false"), "{text}");
        assert!(toml::from_str::<EvalSection>("horizon = 3\n").is_err(), "unknown keys are refused");
    }

    /// `policy::files::EvalKeys` reads these keys leniently for `vla serve` and the Python package
    /// (a newer trainer's extra keys must not break them, so it cannot be this strict struct);
    /// both must read a run config the same way.
    #[test]
    fn the_policy_crate_reads_the_inference_keys_as_written() {
        let read = |e: &EvalSection| {
            let text = format!("[eval]\n{}", toml::to_string(e).unwrap());
            policy::files::Preprocessing::parse(&text, std::path::Path::new("run_config.toml")).unwrap().eval
        };
        let d = EvalSection::default();
        let k = read(&d);
        let want = policy::files::EvalKeys::default();
        assert_eq!(k, want, "the defaults agree");
        let e = EvalSection {
            fast_render: true,
            lean_render: true,
            image_size: Some(64),
            ensemble: true,
            ensemble_decay: 0.2,
            sticky_gripper: 3,
            median_decoding: true,
            ..d
        };
        let k = read(&e);
        assert_eq!(
            (
                k.fast_render,
                k.image_size,
                k.action_horizon,
                k.ensemble,
                k.ensemble_decay,
                k.sticky_gripper,
                k.median_decoding
            ),
            (true, Some(64), None, true, 0.2, 3, true)
        );
        assert!(k.lean_render);
        let k = read(&EvalSection { action_horizon: Some(4), ..EvalSection::default() });
        assert_eq!(k.action_horizon, Some(4));
    }

    #[test]
    fn bad_keys_are_named() {
        let bad = |e: EvalSection| e.check().unwrap_err().0;
        let d = EvalSection::default();
        assert_eq!(bad(EvalSection { action_horizon: Some(0), ..d.clone() }), "eval.action_horizon");
        assert_eq!(bad(EvalSection { action_horizon: Some(2), ensemble: true, ..d.clone() }), "eval.ensemble");
        assert_eq!(bad(EvalSection { ensemble_decay: f64::NAN, ..d.clone() }), "eval.ensemble_decay");
        assert_eq!(bad(EvalSection { image_size: Some(4), ..d.clone() }), "eval.image_size");
        assert_eq!(bad(EvalSection { workers: 0, ..d }), "eval");
    }

    #[test]
    fn flags_replace_the_configured_execution() {
        let d = EvalSection::default();
        assert_eq!(d.execution_choice(None, false, None), (None, false, None), "unset = K");
        let h4 = EvalSection { action_horizon: Some(4), ..d.clone() };
        assert_eq!(h4.execution_choice(None, false, None), (Some(4), false, None));
        assert_eq!(h4.execution_choice(Some(2), false, None), (Some(2), false, None));
        assert_eq!(h4.execution_choice(None, true, None), (None, true, Some(0.01)));
        let ens = EvalSection { ensemble: true, ensemble_decay: 0.1, ..d };
        assert_eq!(ens.execution_choice(None, false, None), (None, true, Some(0.1)));
        assert_eq!(ens.execution_choice(None, false, Some(0.5)), (None, true, Some(0.5)));
        assert_eq!(ens.execution_choice(Some(1), false, None), (Some(1), false, None), "a horizon turns it off");
        // A decay without any ensemble is passed on, so `Execution::resolve` refuses it.
        assert_eq!(EvalSection::default().execution_choice(None, false, Some(0.5)), (None, false, Some(0.5)));
    }
}
