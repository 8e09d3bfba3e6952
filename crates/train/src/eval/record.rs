//! What an evaluation leaves on disk while it runs, so that it can be killed and resumed:
//!
//! - `episodes.jsonl`: one [`EpisodeRecord`] per finished episode, appended and flushed line by
//!   line. A rerun with the same `--out` skips every (task, seed, episode) already recorded.
//!   A last line cut by a kill (no trailing newline) is dropped on open; a later record of the
//!   same key replaces an earlier one (how retried errors supersede their failures).
//! - `eval_config.json`: the settings the episodes were recorded under ([`Manifest`]). A rerun
//!   under other settings (another checkpoint, step limit, render size, ...) is refused instead
//!   of mixing results.
use super::chunking::Execution;
use super::error::{EvalError, Result};
use super::plan::EpisodeKey;
use data::analysis::stats::Outcome;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// One finished (or failed-to-run) episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeRecord {
    /// `suite/name`.
    pub task: String,
    pub seed: u64,
    pub episode: usize,
    /// Official init state the episode started from (`None`: a sampled layout, `vla select`).
    pub init: Option<usize>,
    /// `Reset::Sampled` seed of the layout a `vla select` episode started from.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub layout_seed: Option<u64>,
    pub success: bool,
    /// Policy steps taken (settle steps excluded).
    pub steps: usize,
    pub max_steps: usize,
    /// The approach rule (`data::analysis::phases`) fired at some step.
    pub approach_reached: bool,
    /// Step after which it fired (0 = already at the start).
    pub approach_step: Option<usize>,
    /// The gripper's smallest distance (m, 0.1 mm) to the primary object's collision box while
    /// the object stood still; with `object_moved_step`, the approach outcome under any margin
    /// (`data::analysis::phases::reached_with_margin`). Absent in records written before
    /// the box rule existed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub approach_closest_m: Option<f64>,
    /// The step the primary object first stood more than the rule's displacement from its start.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub object_moved_step: Option<usize>,
    /// Scripted experts only: the step the gripper was first commanded to close.
    pub grasp_step: Option<usize>,
    /// Phase outcome; `None` when the episode failed to run.
    pub outcome: Option<Outcome>,
    /// Why the episode could not run (simulator, worker or policy error).
    pub error: Option<String>,
    pub worker: usize,
    pub wall_s: f64,
    /// Time inside the policy (inference, or the expert's own scene queries).
    pub policy_s: f64,
    /// Time in `step` and the per-step object-pose query.
    pub env_s: f64,
    /// Policy forward passes (VLA only; fewer than `steps` when chunks are executed open loop).
    #[serde(default)]
    pub queries: Option<usize>,
    /// GIF written for this episode, relative to the output directory.
    pub video: Option<String>,
}

impl EpisodeRecord {
    pub fn key(&self) -> EpisodeKey {
        EpisodeKey { task: self.task.clone(), seed: self.seed, episode: self.episode }
    }
}

/// The append-only episode log of one output directory.
pub struct EpisodeLog {
    path: PathBuf,
    file: Mutex<std::fs::File>,
    records: Mutex<BTreeMap<EpisodeKey, EpisodeRecord>>,
}

/// Parses JSON lines; drops an unterminated last line (a write cut by a kill). Returns the
/// records and the byte length of the intact prefix.
pub fn parse_lines(path: &Path, text: &str) -> Result<(Vec<EpisodeRecord>, usize)> {
    let intact = text.rfind('\n').map(|i| i + 1).unwrap_or(0);
    let mut out = Vec::new();
    for (i, line) in text[..intact].lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let r: EpisodeRecord = serde_json::from_str(line).map_err(|e| EvalError::Parse {
            path: path.to_path_buf(),
            line: Some(i + 1),
            message: e.to_string(),
        })?;
        out.push(r);
    }
    Ok((out, intact))
}

impl EpisodeLog {
    /// Opens (creating) `path` and loads what it holds.
    pub fn open(path: &Path) -> Result<Self> {
        let text = match std::fs::read_to_string(path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => String::new(),
            Err(e) => return Err(EvalError::io(path)(e)),
        };
        let (list, intact) = parse_lines(path, &text)?;
        if intact < text.len() {
            tracing::warn!(
                "{}: dropping an unfinished last line ({} bytes) left by an interrupted run",
                path.display(),
                text.len() - intact
            );
            let f = std::fs::OpenOptions::new().write(true).open(path).map_err(EvalError::io(path))?;
            f.set_len(intact as u64).map_err(EvalError::io(path))?;
        }
        let file = std::fs::OpenOptions::new().create(true).append(true).open(path).map_err(EvalError::io(path))?;
        let records = list.into_iter().map(|r| (r.key(), r)).collect();
        Ok(Self { path: path.to_path_buf(), file: Mutex::new(file), records: Mutex::new(records) })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The record of a key, if any.
    pub fn get(&self, key: &EpisodeKey) -> Option<EpisodeRecord> {
        self.records.lock().ok()?.get(key).cloned()
    }

    /// Appends one record as a line and flushes it.
    pub fn append(&self, r: &EpisodeRecord) -> Result<()> {
        let mut line = serde_json::to_vec(r).map_err(|e| EvalError::Parse {
            path: self.path.clone(),
            line: None,
            message: e.to_string(),
        })?;
        line.push(b'\n');
        {
            let mut f = self.file.lock().map_err(|_| EvalError::Plan("episode log lock poisoned".into()))?;
            f.write_all(&line).map_err(EvalError::io(&self.path))?;
            f.flush().map_err(EvalError::io(&self.path))?;
        }
        if let Ok(mut m) = self.records.lock() {
            m.insert(r.key(), r.clone());
        }
        Ok(())
    }

    /// Every record, by key.
    pub fn records(&self) -> BTreeMap<EpisodeKey, EpisodeRecord> {
        self.records.lock().map(|m| m.clone()).unwrap_or_default()
    }
}

/// The settings that make episodes comparable; stored as `eval_config.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// `vla`, `expert` or `zero`.
    pub policy: String,
    /// Resolved checkpoint directory (VLA only).
    pub checkpoint: Option<String>,
    /// `original` (LIBERO's instruction) or `apa` (Step 3 formatting), VLA only.
    pub instructions: Option<String>,
    pub step_limit: String,
    /// Simulator render size (square); frames are resized to the model's input size.
    pub render_size: usize,
    pub fast_render: bool,
    /// The lean render profile (fast render with fewer lights; absent = false in manifests
    /// written before it existed). Part of what a resume must match, like `fast_render`.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub lean_render: bool,
    /// The control loop that ran the episodes (`rust` or `python`; absent in manifests written
    /// before the Rust loop existed, which ran robosuite's). Not held to on resume: the two loops
    /// end each step within round-off of each other, so a resumed evaluation may continue with
    /// the other one, and says so.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sim_loop: Option<String>,
    pub settle_steps: usize,
    pub approach_rule: data::analysis::phases::ApproachRule,
    /// How the VLA's action chunks are executed (K, and H or the ensembling decay); `None` for
    /// the scripted policies. Manifests written before chunks existed lack it: for a VLA they
    /// executed one action per query of a K = 1 model, [`Execution::single_step`].
    #[serde(default)]
    pub action_execution: Option<Execution>,
    /// `sampled` when the episodes start from sampled layouts (`vla select`); absent for
    /// official init states, so older manifests still match.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub starts: Option<String>,
    /// sha256 of the evaluated checkpoint's weights (VLA only), so a result names the policy
    /// that made it (`vla export --eval` checks it). Absent in manifests written before it,
    /// which still match.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub weights_sha256: Option<String>,
    /// `i/N` for a shard of an evaluation (`vla eval --shard`, `eval/shard.rs`); absent for a
    /// whole evaluation and for the merge of its shards.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shard: Option<String>,
}

impl Manifest {
    /// The chunk execution, with a VLA manifest from before chunks read as single-step.
    pub fn execution(&self) -> Option<Execution> {
        self.action_execution.or_else(|| (self.policy == "vla").then(Execution::single_step))
    }

    /// Writes the manifest, or checks it against the one already in `path`.
    pub fn write_or_check(&self, path: &Path) -> Result<()> {
        match std::fs::read_to_string(path) {
            Ok(text) => {
                let old: Manifest = serde_json::from_str(&text).map_err(|e| EvalError::Parse {
                    path: path.to_path_buf(),
                    line: None,
                    message: e.to_string(),
                })?;
                old.check_matches(self, path)
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                let bytes = serde_json::to_vec_pretty(self).map_err(|e| EvalError::Parse {
                    path: path.to_path_buf(),
                    line: None,
                    message: e.to_string(),
                })?;
                crate::rundir::write_atomic(path, &bytes).map_err(|e| EvalError::Io {
                    path: path.to_path_buf(),
                    error: std::io::Error::other(format!("{e:#}")),
                })
            }
            Err(e) => Err(EvalError::io(path)(e)),
        }
    }

    /// Checks that episodes recorded under `self` (read from `path`) may be counted with new
    /// ones under `now`: every field equal, except the control loop (warned about) and a
    /// weights hash the older manifest lacks.
    pub fn check_matches(self, now: &Manifest, path: &Path) -> Result<()> {
        let mut old = self;
        old.action_execution = old.execution();
        if old.sim_loop != now.sim_loop {
            tracing::warn!(
                "{}: its episodes ran with the {} control loop, the new ones with {}",
                path.display(),
                old.sim_loop.as_deref().unwrap_or("python"),
                now.sim_loop.as_deref().unwrap_or("python")
            );
            old.sim_loop.clone_from(&now.sim_loop);
        }
        if old.weights_sha256.is_none() {
            old.weights_sha256.clone_from(&now.weights_sha256);
        }
        let (a, b) = (serde_json::to_value(&old).unwrap_or_default(), serde_json::to_value(now).unwrap_or_default());
        if let (Some(a), Some(b)) = (a.as_object(), b.as_object()) {
            // Keys of either side (an optional key, like `starts`, may be absent from one).
            let keys: std::collections::BTreeSet<&String> = a.keys().chain(b.keys()).collect();
            for k in keys {
                let before = a.get(k).cloned().unwrap_or_default();
                let v = &b.get(k).cloned().unwrap_or_default();
                if before != *v {
                    return Err(EvalError::Mismatch {
                        path: path.to_path_buf(),
                        field: k.clone(),
                        before: before.to_string(),
                        now: v.to_string(),
                    });
                }
            }
        }
        Ok(())
    }
}

/// The manifest tests start from: `policy`, no checkpoint, 350 steps, 128 px, LIBERO's render,
/// the 10 settle steps, the default approach rule, official init states.
#[cfg(test)]
pub(crate) fn test_manifest(policy: &str) -> Manifest {
    Manifest {
        policy: policy.into(),
        checkpoint: None,
        instructions: None,
        step_limit: "350".into(),
        render_size: 128,
        fast_render: false,
        lean_render: false,
        sim_loop: None,
        settle_steps: 10,
        approach_rule: Default::default(),
        action_execution: None,
        starts: None,
        weights_sha256: None,
        shard: None,
    }
}

/// A finished (or, with `o = None`, failed) episode record of job `j`, for tests.
#[cfg(test)]
pub(crate) fn test_record(
    plan: &super::plan::Plan,
    j: &super::plan::Job,
    o: Option<data::analysis::stats::Outcome>,
) -> EpisodeRecord {
    use data::analysis::stats::Outcome;
    EpisodeRecord {
        task: plan.key(j).task,
        seed: j.seed,
        episode: j.episode,
        init: j.start.init(),
        layout_seed: None,
        success: o == Some(Outcome::Success),
        steps: 100,
        max_steps: j.max_steps,
        approach_reached: o.is_some_and(|o| o != Outcome::ApproachFailed),
        approach_step: o.filter(|o| *o != Outcome::ApproachFailed).map(|_| 40),
        approach_closest_m: None,
        object_moved_step: None,
        grasp_step: None,
        outcome: o,
        error: o.is_none().then(|| "worker died".to_string()),
        worker: 0,
        wall_s: 5.0,
        policy_s: 1.0,
        env_s: 4.0,
        queries: Some(25),
        video: None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rec(task: &str, episode: usize, success: bool) -> EpisodeRecord {
        EpisodeRecord {
            task: task.into(),
            seed: 0,
            episode,
            init: Some(episode),
            layout_seed: None,
            success,
            steps: 10,
            max_steps: 350,
            approach_reached: success,
            approach_step: success.then_some(3),
            approach_closest_m: None,
            object_moved_step: None,
            grasp_step: None,
            outcome: Some(if success { Outcome::Success } else { Outcome::ApproachFailed }),
            error: None,
            worker: 0,
            wall_s: 1.0,
            policy_s: 0.1,
            env_s: 0.5,
            queries: None,
            video: None,
        }
    }

    #[test]
    fn log_appends_reloads_and_drops_a_cut_line() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("episodes.jsonl");
        let log = EpisodeLog::open(&p).unwrap();
        log.append(&rec("s/a", 0, true)).unwrap();
        log.append(&rec("s/a", 1, false)).unwrap();
        drop(log);
        // A kill mid-write leaves half a line.
        let mut f = std::fs::OpenOptions::new().append(true).open(&p).unwrap();
        f.write_all(b"{\"task\":\"s/a\",\"se").unwrap();
        drop(f);
        let log = EpisodeLog::open(&p).unwrap();
        assert_eq!(log.records().len(), 2);
        // A later record of the same key wins.
        log.append(&rec("s/a", 1, true)).unwrap();
        drop(log);
        let log = EpisodeLog::open(&p).unwrap();
        let k = EpisodeKey { task: "s/a".into(), seed: 0, episode: 1 };
        assert!(log.get(&k).unwrap().success);
        assert_eq!(std::fs::read_to_string(&p).unwrap().lines().count(), 3);
    }

    #[test]
    fn a_corrupt_complete_line_names_file_and_line() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("episodes.jsonl");
        let good = serde_json::to_string(&rec("s/a", 0, true)).unwrap();
        std::fs::write(&p, format!("{good}\nnot json\n")).unwrap();
        let e = EpisodeLog::open(&p).err().unwrap().to_string();
        assert!(e.contains("episodes.jsonl line 2"), "{e}");
    }

    #[test]
    fn manifest_mismatch_is_refused() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("eval_config.json");
        let m = test_manifest("zero");
        m.write_or_check(&p).unwrap();
        m.write_or_check(&p).unwrap();
        // A resumed run may switch control loops: they agree within round-off.
        Manifest { sim_loop: Some("rust".into()), ..m.clone() }.write_or_check(&p).unwrap();
        let other = Manifest { step_limit: "220".into(), ..m.clone() };
        let e = other.write_or_check(&p).unwrap_err().to_string();
        assert!(e.contains("step_limit") && e.contains("220"), "{e}");
        // Sampled-layout episodes (`vla select`) never mix with official ones, either way round.
        let sampled = Manifest { starts: Some("sampled".into()), ..m.clone() };
        assert!(sampled.write_or_check(&p).unwrap_err().to_string().contains("starts"));
        let q = d.path().join("sampled.json");
        sampled.write_or_check(&q).unwrap();
        assert!(m.write_or_check(&q).unwrap_err().to_string().contains("starts"));
    }

    #[test]
    fn chunk_execution_is_part_of_the_manifest() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("eval_config.json");
        let whole = Execution::resolve(8, None, false, None).unwrap();
        let m = Manifest {
            checkpoint: Some("/runs/a/ckpt-00001000".into()),
            instructions: Some("original".into()),
            fast_render: true,
            action_execution: Some(whole),
            ..test_manifest("vla")
        };
        m.write_or_check(&p).unwrap();
        assert!(std::fs::read_to_string(&p).unwrap().contains("\"action_horizon\": 8"));
        m.write_or_check(&p).unwrap();
        for other in [
            Execution::resolve(8, Some(4), false, None).unwrap(),
            Execution::resolve(8, None, true, None).unwrap(),
            Execution::resolve(8, None, true, Some(0.1)).unwrap(),
        ] {
            let e = Manifest { action_execution: Some(other), ..m.clone() }.write_or_check(&p).unwrap_err().to_string();
            assert!(e.contains("action_execution"), "{e}");
        }
        // A manifest from before chunks (no field) stands for K = 1, H = 1.
        let legacy = d.path().join("legacy.json");
        let mut v = serde_json::to_value(&m).unwrap();
        v.as_object_mut().unwrap().remove("action_execution");
        std::fs::write(&legacy, serde_json::to_vec(&v).unwrap()).unwrap();
        let single = Manifest { action_execution: Some(Execution::single_step()), ..m.clone() };
        single.write_or_check(&legacy).unwrap();
        assert!(m.write_or_check(&legacy).is_err());
    }
}
