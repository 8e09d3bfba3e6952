//! What an evaluation takes from the checkpoint when a flag is unset, shared
//! by `vla eval` and `vla select`, so `vla eval --checkpoint DIR --out OUT` reproduces the
//! checkpoint's protocol:
//!
//! - **Render mode**: `--fast-render` / `--no-fast-render` / `--lean-render` /
//!   `--no-lean-render`, else fast (or lean) when the run config's `[eval] fast_render` (or
//!   `lean_render`) is true or the training data's `datagen-last-run.json` recorded it (the
//!   frames then look like the training frames), else LIBERO's default.
//! - **Render size**: `--image-size`, else `[eval] image_size`, else the training data's frame
//!   size (frames are then resized to the model input exactly as in training), else 128.
//! - **Chunk execution**: `--action-horizon` / `--ensemble` / `--ensemble-decay` /
//!   `--sticky-gripper` ([`ExecutionArgs`], the same flags on both programs), else the `[eval]`
//!   keys of the same names (`EvalSection::execution_choice`).
use crate::config::{Config, EvalSection};
use crate::eval::chunking::Execution;
use crate::eval::vla_policy::VlaSource;
use anyhow::{Context, Result};
use data::task_set::parse_task_set;
use data::tasks::Task;
use std::path::{Path, PathBuf};

/// Frame size of the run's training data (the first task file that opens), if any.
pub fn training_frame_size(run: &Config) -> Option<usize> {
    let tasks = parse_task_set(&run.data.tasks).ok()?;
    tasks.iter().find_map(|t| {
        let f = data::training_set::task_file(&run.data.root, t).ok()?;
        let r = data::format::DatasetReader::open(&f).ok()?;
        let (h, w) = r.image_size(0).ok()?;
        (h == w).then_some(h)
    })
}

/// How an evaluation draws its frames: fast render, the lean profile on top of it (`lean`
/// implies `fast`), and the square render size.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Render {
    pub fast: bool,
    pub lean: bool,
    pub size: usize,
}

/// The profile's name as logs and warnings print it.
pub fn profile_name(fast: bool, lean: bool) -> &'static str {
    match (fast, lean) {
        (_, true) => "lean",
        (true, false) => "fast",
        (false, false) => "default",
    }
}

/// The render mode the datagen run that wrote the training data recorded, `(fast, lean)`, with
/// its file (records older than the lean profile have no `lean_render`: false).
pub fn recorded_render_mode(run: &Config) -> Option<((bool, bool), PathBuf)> {
    let p = run.data.root.join("datagen-last-run.json");
    let text = std::fs::read_to_string(&p).ok()?;
    let v: serde_json::Value = serde_json::from_str(&text).ok()?;
    let fast = v.get("fast_render").and_then(|f| f.as_bool())?;
    let lean = v.get("lean_render").and_then(|f| f.as_bool()).unwrap_or(false);
    Some(((fast || lean, lean), p))
}

/// The render mode: the flag, else fast when the config or the training data says so.
pub fn choose_fast_render(flag: Option<bool>, section: bool, recorded: Option<bool>) -> bool {
    flag.unwrap_or(section || recorded == Some(true))
}

/// The render size: the flag, else the config key, else the training data's, else 128.
pub fn choose_render_size(flag: Option<usize>, section: Option<usize>, data: Option<usize>) -> usize {
    flag.or(section).or(data).unwrap_or(128)
}

/// `--fast-render` → `Some(true)`, `--no-fast-render` → `Some(false)`, neither → `None`.
pub fn fast_render_flag(fast: bool, no_fast: bool) -> Option<bool> {
    match (fast, no_fast) {
        (true, _) => Some(true),
        (false, true) => Some(false),
        (false, false) => None,
    }
}

/// The lean profile asked for on the command line: `--lean-render` → `Some(true)`; any other
/// render flag (`--fast-render`, `--no-fast-render`, `--no-lean-render`) pins it off; none →
/// `None` (the checkpoint's or its data's).
pub fn lean_render_flag(lean: bool, no_lean: bool, fast_flag: Option<bool>) -> Option<bool> {
    if lean {
        Some(true)
    } else if no_lean || fast_flag.is_some() {
        Some(false)
    } else {
        None
    }
}

/// Render mode and size for a policy of `run` (`None`: the scripted policies, which have no
/// training data), with a warning when the frames will not look like the training frames.
pub fn render_for(
    run: Option<&Config>,
    fast_flag: Option<bool>,
    lean_flag: Option<bool>,
    size_flag: Option<usize>,
) -> Render {
    let section = run.map(|r| r.eval.clone()).unwrap_or_default();
    let recorded = run.and_then(recorded_render_mode);
    let lean = choose_fast_render(lean_flag, section.lean_render, recorded.as_ref().map(|r| r.0 .1));
    let fast = lean
        || choose_fast_render(fast_flag, section.fast_render || section.lean_render, recorded.as_ref().map(|r| r.0 .0));
    let now = profile_name(fast, lean);
    match (&recorded, run) {
        (Some(((f, l), p)), _) if (*f, *l) != (fast, lean) => tracing::warn!(
            "the training data was rendered with the {} render profile ({}), this evaluation uses {now}: the images will look different",
            profile_name(*f, *l),
            p.display()
        ),
        (None, Some(r)) if fast_flag.is_none() && lean_flag.is_none() && !section.fast_render && !section.lean_render => {
            tracing::warn!(
                "no render mode recorded under {} (datagen-last-run.json) and none in the checkpoint's [eval] fast_render / lean_render; rendering with the default profile (set --fast-render or --lean-render if the training data used one)",
                r.data.root.display()
            )
        }
        _ => {}
    }
    let data_size = if size_flag.or(section.image_size).is_none() { run.and_then(training_frame_size) } else { None };
    if let (None, None, None, Some(r)) = (size_flag, section.image_size, data_size, run) {
        tracing::warn!(
            "cannot read the training data's frame size under {}; rendering at 128 (set --image-size or eval.image_size)",
            r.data.root.display()
        );
    }
    Render { fast, lean, size: choose_render_size(size_flag, section.image_size, data_size) }
}

/// How predicted action chunks are executed (`eval/chunking.rs`); unset flags take the
/// checkpoint's `[eval]` keys.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct ExecutionArgs {
    /// Execute the first H of the K actions the policy predicts per query, then query again
    /// (1..=K; default the checkpoint's `[eval] action_horizon`, else K = model.chunk). Not with
    /// --ensemble.
    #[arg(long, conflicts_with = "ensemble")]
    pub action_horizon: Option<usize>,
    /// ACT temporal ensembling: query every step and execute the weighted mean of every stored
    /// prediction for that step (weights exp(-m i), i = 0 the oldest; gripper snapped to ±1).
    /// Default: the checkpoint's `[eval] ensemble`.
    #[arg(long)]
    pub ensemble: bool,
    /// m of the ensembling weights exp(-m i) (default the checkpoint's `[eval] ensemble_decay`,
    /// 0.01, ACT's); needs --ensemble or `[eval] ensemble = true`.
    #[arg(long, allow_hyphen_values = true)]
    pub ensemble_decay: Option<f64>,
    /// Once the executed gripper command switches, hold it for N steps whatever the policy asks
    /// (SimplerEnv's sticky gripper; 0 = off; default the checkpoint's `[eval] sticky_gripper`).
    #[arg(long, value_name = "N")]
    pub sticky_gripper: Option<usize>,
    /// Decode each action token as its logits' median bin instead of the argmax (default the
    /// checkpoint's `[eval] median_decoding`).
    #[arg(long)]
    pub median_decoding: bool,
}

impl ExecutionArgs {
    /// Whether any of these flags was given.
    pub fn any(&self) -> bool {
        self.action_horizon.is_some()
            || self.ensemble
            || self.ensemble_decay.is_some()
            || self.sticky_gripper.is_some()
            || self.median_decoding
    }
}

/// Loads the policy of checkpoint `dir` for `tasks` with the chunk execution the flags and the
/// checkpoint's `[eval]` keys ask for.
pub fn load_policy(
    dir: &Path,
    tasks: &[&'static Task],
    section: &EvalSection,
    flags: &ExecutionArgs,
) -> Result<(VlaSource, Execution)> {
    let s = VlaSource::load(dir, tasks)?;
    let (h, e, m) = section.execution_choice(flags.action_horizon, flags.ensemble, flags.ensemble_decay);
    let exec = Execution::resolve(s.config().chunk, h, e, m)
        .with_context(|| format!("checkpoint {}", dir.display()))?
        .with_sticky_gripper(flags.sticky_gripper.unwrap_or(section.sticky_gripper))
        .with_median_decoding(flags.median_decoding || section.median_decoding);
    Ok((s.with_execution(exec)?, exec))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_render_mode_follows_the_checkpoint_unless_a_flag_is_given() {
        // Nothing given: the training data's mode.
        assert!(choose_fast_render(None, false, Some(true)));
        assert!(!choose_fast_render(None, false, Some(false)));
        assert!(!choose_fast_render(None, false, None));
        // The config's explicit `fast_render = true` wins over the data.
        assert!(choose_fast_render(None, true, Some(false)));
        // Flags win over both.
        assert!(!choose_fast_render(Some(false), true, Some(true)));
        assert!(choose_fast_render(Some(true), false, Some(false)));
        assert_eq!(fast_render_flag(false, false), None);
        assert_eq!(fast_render_flag(true, false), Some(true));
        assert_eq!(fast_render_flag(false, true), Some(false));
    }

    #[test]
    fn any_render_flag_pins_the_lean_profile() {
        assert_eq!(lean_render_flag(false, false, None), None);
        assert_eq!(lean_render_flag(true, false, None), Some(true));
        assert_eq!(lean_render_flag(false, true, None), Some(false));
        assert_eq!(lean_render_flag(false, false, Some(true)), Some(false));
        assert_eq!(lean_render_flag(false, false, Some(false)), Some(false));
        assert_eq!(
            (profile_name(false, false), profile_name(true, false), profile_name(true, true)),
            ("default", "fast", "lean")
        );
    }

    /// A training set generated with `--lean-render` is evaluated lean; any render flag pins the
    /// profile; a record older than the lean profile means fast render alone.
    #[test]
    fn the_lean_profile_follows_the_training_data_unless_a_flag_is_given() {
        let d = tempfile::tempdir().unwrap();
        let record = |text: &str| std::fs::write(d.path().join("datagen-last-run.json"), text).unwrap();
        let mut run = Config::default();
        run.data.root = d.path().to_path_buf();
        let at = |fast, lean| render_for(Some(&run), fast, lean, Some(64));
        record(r#"{"fast_render": true, "lean_render": true}"#);
        assert_eq!(at(None, None), Render { fast: true, lean: true, size: 64 });
        assert_eq!(
            at(Some(true), lean_render_flag(false, false, Some(true))),
            Render { fast: true, lean: false, size: 64 }
        );
        assert_eq!(
            at(Some(false), lean_render_flag(false, false, Some(false))),
            Render { fast: false, lean: false, size: 64 }
        );
        assert_eq!(at(None, lean_render_flag(false, true, None)), Render { fast: true, lean: false, size: 64 });
        record(r#"{"fast_render": true}"#);
        assert_eq!(at(None, None), Render { fast: true, lean: false, size: 64 });
        assert_eq!(at(None, Some(true)), Render { fast: true, lean: true, size: 64 });
        record(r#"{"fast_render": false}"#);
        assert_eq!(at(None, None), Render { fast: false, lean: false, size: 64 });
        run.eval.lean_render = true;
        assert_eq!(render_for(Some(&run), None, None, Some(64)), Render { fast: true, lean: true, size: 64 });
    }

    #[test]
    fn the_render_size_follows_flag_config_data() {
        assert_eq!(choose_render_size(Some(96), Some(64), Some(128)), 96);
        assert_eq!(choose_render_size(None, Some(64), Some(128)), 64);
        assert_eq!(choose_render_size(None, None, Some(224)), 224);
        assert_eq!(choose_render_size(None, None, None), 128);
    }
}
