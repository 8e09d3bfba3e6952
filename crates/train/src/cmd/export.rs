//! `vla export --checkpoint runs/reference/best --out models/core-full [--eval DIR] [--notes FILE]`:
//! a checkpoint as a policy people can ship and evaluate anywhere.
//!
//! The export holds what inference needs and nothing for training: the weights (checked against
//! the model config, every value finite), model config, tokenizer, action and proprio statistics,
//! and the run config with its render protocol resolved (`[eval] fast_render`, `image_size`), so
//! `vla eval --checkpoint models/core-full` reproduces the training data's pixels on a machine
//! that does not have the data. The optimizer state stays behind (it doubles the size). Beside
//! them: the run's `dataset_spec.json`, its `training.png` and `selection.md` when present, the
//! evaluation's `eval.md` / `success.png` / `eval.json` / `eval_config.json` (`--eval`), and a
//! `README.md` with the provenance (source checkpoint, step, commit, training time and samples/s from
//! `metrics.jsonl`, sha256 of the weights) under the caller's notes (`--notes`).
//!
//! Written to a temporary directory next to `--out` and renamed; an existing export is replaced
//! only with `--force`, and only after the new one is complete.
use crate::cmd::eval::defaults::render_for;
use crate::rundir::{resolve_checkpoint, write_atomic, write_json};
use crate::trainer::checkpoint::{read_json, read_policy_files, write_policy_files, TrainState};
use crate::trainer::curves::{parse_metrics, Curves};
use anyhow::{bail, Context, Result};
use sha2::{Digest, Sha256};
use std::path::{Path, PathBuf};

#[derive(clap::Args, Debug, Clone)]
pub struct Args {
    /// The checkpoint: a checkpoint directory, a run directory (its `last`), or a `last` / `best` file.
    #[arg(long)]
    pub checkpoint: PathBuf,
    /// The export directory (e.g. models/core-full).
    #[arg(long)]
    pub out: PathBuf,
    /// A `vla eval` directory of this checkpoint: its eval.md, success.png, eval.json (the record
    /// `vla report` and `vla compare` read) and eval_config.json go along.
    #[arg(long)]
    pub eval: Option<PathBuf>,
    /// A markdown file put at the top of the export's README.md (what it is, the commands that made it).
    #[arg(long)]
    pub notes: Option<PathBuf>,
    /// Replace an existing export.
    #[arg(long)]
    pub force: bool,
}

/// Files of the run directory that travel with the policy when they exist.
const RUN_FILES: [&str; 3] = ["dataset_spec.json", "training.png", "selection.md"];
/// Files of an evaluation directory that travel with the policy.
const EVAL_FILES: [&str; 4] = ["eval.md", "success.png", "eval.json", "eval_config.json"];

pub fn run(a: Args) -> Result<()> {
    let ck = resolve_checkpoint(&a.checkpoint)?;
    if a.out.exists() && !a.force {
        bail!(
            "{} exists; pass --force to replace it (the old export is kept until the new one is complete)",
            a.out.display()
        );
    }
    if let Some(e) = &a.eval {
        anyhow::ensure!(
            e.join("eval.md").is_file(),
            "--eval {}: no eval.md there (is it a `vla eval --out` directory?)",
            e.display()
        );
    }
    let notes = match &a.notes {
        Some(p) => Some(std::fs::read_to_string(p).with_context(|| format!("reading --notes {}", p.display()))?),
        None => None,
    };
    let mut files = read_policy_files(&ck)?;
    let weights = ck.join("model.safetensors");
    let params = check_weights(&files.model_config, &weights)?;
    // Resolve the render protocol now, while the training data may still be on this machine.
    let (fast, size) = render_for(Some(&files.run_config), None, None);
    files.run_config.eval.fast_render = fast;
    files.run_config.eval.image_size = Some(size);

    let parent = a.out.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    std::fs::create_dir_all(parent).with_context(|| format!("creating {}", parent.display()))?;
    let name = a.out.file_name().and_then(|n| n.to_str()).context("--out needs a directory name")?;
    let tmp = parent.join(format!(".{name}.export.tmp"));
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).with_context(|| format!("removing the stale {}", tmp.display()))?;
    }
    std::fs::create_dir_all(&tmp).with_context(|| format!("creating {}", tmp.display()))?;
    copy(&weights, &tmp.join("model.safetensors"))?;
    write_policy_files(&tmp, &files)?;
    if ck.join("state.json").is_file() {
        copy(&ck.join("state.json"), &tmp.join("state.json"))?;
    }
    let run_dir = ck.parent().unwrap_or(Path::new("."));
    for f in RUN_FILES {
        if run_dir.join(f).is_file() {
            copy(&run_dir.join(f), &tmp.join(f))?;
        }
    }
    if let Some(e) = &a.eval {
        for f in EVAL_FILES {
            if e.join(f).is_file() {
                copy(&e.join(f), &tmp.join(f))?;
            }
        }
    }
    let step = read_step(&ck);
    let prov = Provenance {
        source: ck.display().to_string(),
        step,
        commit: git_commit(),
        exported_at: chrono_now(),
        parameters: params,
        weights_sha256: sha256_file(&weights)?,
        weights_bytes: std::fs::metadata(&weights).map(|m| m.len()).unwrap_or(0),
        fast_render: fast,
        image_size: size,
        training: training_facts(&run_dir.join("metrics.jsonl"), step),
    };
    write_json(&tmp.join("provenance.json"), &prov)?;
    write_atomic(&tmp.join("README.md"), readme(notes.as_deref(), &prov).as_bytes())?;
    publish(&tmp, &a.out)?;
    println!(
        "exported {} (step {}, {} parameters, {:.1} MB) to {}",
        ck.display(),
        prov.step.map(|s| s.to_string()).unwrap_or_else(|| "?".into()),
        params,
        dir_bytes(&a.out) as f64 / 1e6,
        a.out.display()
    );
    Ok(())
}

#[derive(serde::Serialize)]
struct Provenance {
    source: String,
    step: Option<usize>,
    commit: String,
    exported_at: String,
    parameters: usize,
    weights_sha256: String,
    weights_bytes: u64,
    fast_render: bool,
    image_size: usize,
    training: TrainingFacts,
}

/// What `metrics.jsonl` says about the training run's cost.
#[derive(serde::Serialize, Default, Debug, PartialEq)]
pub struct TrainingFacts {
    /// Sum over the run's invocations (a resumed run restarts its clock) of each one's last `elapsed_s`.
    pub wall_s: Option<f64>,
    /// Median of the logged `samples_per_s` windows.
    pub median_samples_per_s: Option<f64>,
    pub last_step: Option<usize>,
    pub last_loss: Option<f64>,
}

/// The training cost from a run's curves (`trainer::curves::parse_metrics`) up to the exported
/// checkpoint's step `up_to` (all of it when unknown): a run trained on past the selected
/// checkpoint did not spend that time on it.
pub fn training_facts_from(c: &Curves, up_to: Option<usize>) -> TrainingFacts {
    let keep = |p: &&(u64, f64)| up_to.is_none_or(|s| p.0 <= s as u64);
    let mut wall = 0.0;
    let mut prev: Option<f64> = None;
    for &(_, e) in c.elapsed.iter().filter(keep) {
        if let Some(p) = prev.filter(|&p| e < p) {
            wall += p; // the clock restarted: a resumed invocation
        }
        prev = Some(e);
    }
    let mut sps: Vec<f64> = c.samples_per_s.iter().filter(keep).map(|p| p.1).collect();
    sps.sort_by(|a, b| a.total_cmp(b));
    let last = c.loss.iter().rfind(|p| keep(p));
    TrainingFacts {
        wall_s: prev.map(|l| wall + l),
        median_samples_per_s: sps.get(sps.len() / 2).copied(),
        last_step: last.map(|p| p.0 as usize),
        last_loss: last.map(|p| p.1),
    }
}

/// `training_facts_from` of the run's `metrics.jsonl`; empty (with a warning) when it is missing or unreadable.
fn training_facts(metrics: &Path, up_to: Option<usize>) -> TrainingFacts {
    let parsed = std::fs::read_to_string(metrics)
        .map_err(anyhow::Error::from)
        .and_then(|t| parse_metrics(&t).map_err(anyhow::Error::from));
    match parsed {
        Ok(c) => training_facts_from(&c, up_to),
        Err(e) => {
            tracing::warn!("{}: {e}; the export records no training cost", metrics.display());
            TrainingFacts::default()
        }
    }
}

/// Loads the weights into the model the config describes (names, shapes, dtypes) and checks every value is finite.
fn check_weights(cfg: &model::VlaConfig, path: &Path) -> Result<usize> {
    let (varmap, _) = model::load_model(cfg, path).with_context(|| format!("loading {}", path.display()))?;
    for v in varmap.all_vars() {
        let vals: Vec<f32> = v.as_tensor().flatten_all()?.to_vec1()?;
        if vals.iter().any(|x| !x.is_finite()) {
            bail!("{}: a tensor holds NaN or infinite values; refusing to export it", path.display());
        }
    }
    Ok(model::count_params(&varmap))
}

fn read_step(ck: &Path) -> Option<usize> {
    read_json::<TrainState>(&ck.join("state.json")).ok().map(|s| s.step)
}

fn git_commit() -> String {
    std::process::Command::new("git")
        .args(["rev-parse", "--short=12", "HEAD"])
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
        .unwrap_or_else(|| "unknown".into())
}

fn chrono_now() -> String {
    let secs = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs()).unwrap_or(0);
    utc_date(secs)
}

/// `YYYY-MM-DD HH:MM UTC` of a unix time (the proleptic Gregorian calendar, days-from-civil inverted).
pub fn utc_date(secs: u64) -> String {
    let days = (secs / 86_400) as i64;
    let rem = secs % 86_400;
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1_460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!("{y:04}-{m:02}-{d:02} {:02}:{:02} UTC", rem / 3600, (rem % 3600) / 60)
}

fn sha256_file(p: &Path) -> Result<String> {
    let bytes = std::fs::read(p).with_context(|| format!("reading {}", p.display()))?;
    Ok(Sha256::digest(&bytes).iter().map(|b| format!("{b:02x}")).collect())
}

fn copy(from: &Path, to: &Path) -> Result<()> {
    std::fs::copy(from, to).with_context(|| format!("copying {} to {}", from.display(), to.display()))?;
    Ok(())
}

fn dir_bytes(d: &Path) -> u64 {
    std::fs::read_dir(d)
        .map(|it| it.flatten().filter_map(|e| e.metadata().ok()).filter(|m| m.is_file()).map(|m| m.len()).sum())
        .unwrap_or(0)
}

/// Replaces `out` with the complete `tmp`: the old export is moved aside first and removed last.
fn publish(tmp: &Path, out: &Path) -> Result<()> {
    let old = out.with_extension("old-export");
    if out.exists() {
        if old.exists() {
            std::fs::remove_dir_all(&old).with_context(|| format!("removing {}", old.display()))?;
        }
        std::fs::rename(out, &old).with_context(|| format!("moving {} aside", out.display()))?;
    }
    std::fs::rename(tmp, out).with_context(|| format!("renaming {} to {}", tmp.display(), out.display()))?;
    if old.exists() {
        std::fs::remove_dir_all(&old).with_context(|| format!("removing {}", old.display()))?;
    }
    Ok(())
}

fn readme(notes: Option<&str>, p: &Provenance) -> String {
    let mut s = String::new();
    match notes {
        Some(n) => {
            s.push_str(n.trim_end());
            s.push_str("\n\n");
        }
        None => s.push_str("# Exported policy\n\n"),
    }
    let t = &p.training;
    let opt = |x: Option<f64>, f: &dyn Fn(f64) -> String| x.map(f).unwrap_or_else(|| "not recorded".into());
    s.push_str("## Provenance (written by `vla export`)\n\n");
    s.push_str("| | |\n|---|---|\n");
    s.push_str(&format!("| source checkpoint | `{}` |\n", p.source));
    s.push_str(&format!("| step | {} |\n", p.step.map(|x| x.to_string()).unwrap_or_else(|| "?".into())));
    s.push_str(&format!("| commit | `{}` |\n", p.commit));
    s.push_str(&format!("| parameters | {} |\n", p.parameters));
    s.push_str(&format!("| weights | {} bytes, sha256 `{}` |\n", p.weights_bytes, p.weights_sha256));
    s.push_str(&format!("| render protocol | fast_render = {}, {} px |\n", p.fast_render, p.image_size));
    s.push_str(&format!(
        "| training wall time | {} |\n",
        opt(t.wall_s, &|w| format!("{:.0} s ({:.2} h)", w, w / 3600.0))
    ));
    s.push_str(&format!("| training samples/s (median) | {} |\n", opt(t.median_samples_per_s, &|v| format!("{v:.1}"))));
    s.push_str(&format!("| last logged loss | {} |\n", opt(t.last_loss, &|v| format!("{v:.4}"))));
    s.push_str(&format!("| exported | {} |\n", p.exported_at));
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn training_facts_sum_the_clock_over_resumed_invocations() {
        let text = [
            r#"{"step":50,"loss":3.0,"samples_per_s":90.0,"elapsed_s":20.0}"#,
            r#"{"step":100,"loss":2.5,"samples_per_s":100.0,"elapsed_s":40.0}"#,
            r#"{"step":100,"val_loss":2.7}"#,
            r#"{"step":150,"loss":2.0,"samples_per_s":80.0,"elapsed_s":15.0}"#,
            "not json",
        ]
        .join("\n");
        let f = training_facts_from(&parse_metrics(&text).unwrap(), None);
        assert_eq!(f.wall_s, Some(55.0));
        assert_eq!(f.median_samples_per_s, Some(90.0));
        assert_eq!(f.last_step, Some(150));
        assert_eq!(f.last_loss, Some(2.0));
        // A checkpoint at step 100 of that run: only what led to it.
        let f = training_facts_from(&parse_metrics(&text).unwrap(), Some(100));
        assert_eq!((f.wall_s, f.last_step, f.last_loss), (Some(40.0), Some(100), Some(2.5)));
    }

    #[test]
    fn utc_dates_of_known_instants() {
        assert_eq!(utc_date(0), "1970-01-01 00:00 UTC");
        assert_eq!(utc_date(951_782_400), "2000-02-29 00:00 UTC");
        assert_eq!(utc_date(1_797_570_000), "2026-12-18 05:00 UTC");
    }

    #[test]
    fn training_facts_of_an_empty_log_are_empty() {
        assert_eq!(training_facts_from(&Curves::default(), None), TrainingFacts::default());
    }
}
