//! `vla export --checkpoint runs/reference/best --out models/core-full [--eval DIR] [--notes FILE]`:
//! a checkpoint as a policy people can ship and evaluate anywhere.
//!
//! The export holds what inference needs and nothing for training: the weights (checked against
//! the model config, every value finite), model config, tokenizer, action and proprio statistics,
//! and the run config with its render protocol resolved (`[eval] fast_render`, `lean_render`, `image_size`), so
//! `vla eval --checkpoint models/core-full` reproduces the training data's pixels on a machine
//! that does not have the data. The optimizer state stays behind (it doubles the size). Beside
//! them: the run's `dataset_spec.json`, its `training.png` and `selection.md` when present, the
//! evaluation's `eval.md` / `success.png` / `eval.json` / `eval_config.json` (`--eval`), and a
//! `README.md` with the provenance (source checkpoint, step, commit, training time and samples/s from
//! `metrics.jsonl`, sha256 of the weights) under the caller's notes (`--notes`).
//!
//! Written to a temporary directory next to `--out` and renamed; an existing export is replaced
//! only with `--force`, only when it is an export (`outputs::Kind::Export`: its marker, or the
//! `provenance.json` of an older one), and only after the new one is complete. `--out` may not
//! overlap the checkpoint or the evaluation it is made from. The source weights are checked
//! against their recorded sha256 (`policy::weights`), and `--eval` must be an evaluation of those
//! very weights (the `weights_sha256` of its `eval_config.json`).
use crate::cmd::eval::defaults::render_for;
use crate::outputs::{kind_of, mark, Kind, MARKER};
use crate::rundir::{resolve_checkpoint, write_atomic, write_json};
use crate::trainer::checkpoint::{read_json, read_policy_files, write_policy_files, TrainState};
use crate::trainer::curves::{parse_metrics, parse_selection, Curves};
use crate::trainer::plot::training_plot;
use anyhow::{bail, Context, Result};
use policy::weights::{sha256_file, verify_weights, WEIGHTS};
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

/// Files of the run directory that travel with the policy when they exist (`training.png` is
/// drawn anew, [`plot_training`]).
const RUN_FILES: [&str; 2] = ["dataset_spec.json", "selection.md"];
/// Files of an evaluation directory that travel with the policy.
const EVAL_FILES: [&str; 4] = ["eval.md", "success.png", "eval.json", "eval_config.json"];

pub fn run(a: Args) -> Result<()> {
    let ck = resolve_checkpoint(&a.checkpoint)?;
    let (parent, name) = split_out(&a.out)?;
    finish_interrupted_publish(&a.out, &parent, &name)?;
    refuse_overlap(&a, &ck)?;
    check_target(&a.out, a.force)?;
    // The source's own record first: an export of changed weights would carry a new hash and
    // hide the change.
    let weights_sha256 = verify_weights(&ck)?;
    if let Some(e) = &a.eval {
        check_eval_of(e, &ck, &weights_sha256)?;
    }
    let notes = match &a.notes {
        Some(p) => Some(std::fs::read_to_string(p).with_context(|| format!("reading --notes {}", p.display()))?),
        None => None,
    };
    let mut files = read_policy_files(&ck)?;
    let weights = ck.join(WEIGHTS);
    let params = check_weights(&files.model_config, &weights)?;
    // Resolve the render protocol now, while the training data may still be on this machine.
    let render = render_for(Some(&files.run_config), None, None, None);
    let (fast, size) = (render.fast, render.size);
    files.run_config.eval.fast_render = fast;
    files.run_config.eval.lean_render = render.lean;
    files.run_config.eval.image_size = Some(size);

    std::fs::create_dir_all(&parent).with_context(|| format!("creating {}", parent.display()))?;
    let tmp = parent.join(format!(".{name}.export.tmp"));
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).with_context(|| format!("removing the stale {}", tmp.display()))?;
    }
    std::fs::create_dir_all(&tmp).with_context(|| format!("creating {}", tmp.display()))?;
    mark(&tmp, Kind::Export)?;
    copy(&weights, &tmp.join(WEIGHTS))?;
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
    plot_training(&ck, run_dir, step, &tmp.join("training.png"))?;
    let prov = Provenance {
        source: ck.display().to_string(),
        step,
        commit: git_commit(),
        exported_at: chrono_now(),
        parameters: params,
        weights_sha256,
        weights_bytes: std::fs::metadata(&weights).map(|m| m.len()).unwrap_or(0),
        fast_render: fast,
        lean_render: render.lean,
        image_size: size,
        training: training_facts(&run_dir.join("metrics.jsonl"), step),
    };
    write_json(&tmp.join("provenance.json"), &prov)?;
    write_atomic(&tmp.join("README.md"), readme(notes.as_deref(), &prov).as_bytes())?;
    // The copy is what ships: check it is the bytes that were hashed.
    verify_weights(&tmp)?;
    publish(&tmp, &a.out, &parent, &name)?;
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

/// `--out`'s parent directory (`.` for a bare name) and its file name.
fn split_out(out: &Path) -> Result<(PathBuf, String)> {
    let parent = out.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new(".")).to_path_buf();
    let name = out
        .file_name()
        .and_then(|n| n.to_str())
        .with_context(|| format!("--out {} needs a directory name", out.display()))?;
    Ok((parent, name.to_string()))
}

/// `p` made absolute with its symlinks resolved; a path that does not exist yet is resolved
/// through its nearest existing ancestor.
fn absolute(p: &Path) -> PathBuf {
    if let Ok(c) = std::fs::canonicalize(p) {
        return c;
    }
    match (p.parent().filter(|q| !q.as_os_str().is_empty()), p.file_name()) {
        (Some(parent), Some(name)) => absolute(parent).join(name),
        (None, Some(name)) => absolute(Path::new(".")).join(name),
        _ => p.to_path_buf(),
    }
}

/// `--out` may not be, contain, or sit inside the checkpoint or the evaluation it exports:
/// replacing it would delete the source (and with a run directory, the whole run).
fn refuse_overlap(a: &Args, ck: &Path) -> Result<()> {
    let out = absolute(&a.out);
    let mut sources = vec![("--checkpoint", absolute(ck))];
    if let Some(e) = &a.eval {
        sources.push(("--eval", absolute(e)));
    }
    for (flag, src) in sources {
        if src.starts_with(&out) || out.starts_with(&src) {
            bail!(
                "--out {} overlaps the {flag} source {} (it is the same directory, inside it or contains it); \
                 an export never replaces what it is made from: choose another --out",
                a.out.display(),
                src.display()
            );
        }
    }
    Ok(())
}

/// An existing `--out` is replaced only with `--force`, and only when it is an export.
fn check_target(out: &Path, force: bool) -> Result<()> {
    if !out.exists() && out.symlink_metadata().is_err() {
        return Ok(());
    }
    if !force {
        bail!(
            "{} exists; pass --force to replace it (the old export is kept until the new one is complete)",
            out.display()
        );
    }
    if !out.is_dir() {
        bail!("--out {} is a file, not an export; --force replaces only a directory `vla export` made", out.display());
    }
    match kind_of(out) {
        Some(Kind::Export) => Ok(()),
        Some(k) => bail!(
            "--out {} holds {}, not a policy export; --force replaces only a directory `vla export` made, so it is left as it is",
            out.display(),
            k.describe()
        ),
        None => bail!(
            "--out {} was not made by `vla export` (no {MARKER} marker, no provenance.json); --force replaces only an export, so it is left as it is",
            out.display()
        ),
    }
}

/// The evaluation `--eval` names must be of the exported weights: same sha256 as recorded in
/// its `eval_config.json` (evaluations written before the record: its checkpoint's weights as
/// they are now).
fn check_eval_of(e: &Path, ck: &Path, sha: &str) -> Result<()> {
    anyhow::ensure!(
        e.join("eval.md").is_file(),
        "--eval {}: no eval.md there (is it a `vla eval --out` directory?)",
        e.display()
    );
    let cfg_path = e.join("eval_config.json");
    let m: serde_json::Value = read_json(&cfg_path)?;
    let policy = m.get("policy").and_then(|v| v.as_str()).unwrap_or("?");
    if policy != "vla" {
        bail!(
            "--eval {}: an evaluation of the `{policy}` policy, not of a checkpoint ({})",
            e.display(),
            cfg_path.display()
        );
    }
    let evaluated = m.get("checkpoint").and_then(|v| v.as_str()).unwrap_or("?").to_string();
    let recorded = match m.get("weights_sha256").and_then(|v| v.as_str()) {
        Some(h) => h.to_string(),
        None => {
            let w = Path::new(&evaluated).join(WEIGHTS);
            let now = sha256_file(&w).with_context(|| {
                format!(
                    "--eval {}: {} records no weights_sha256 and its checkpoint {evaluated} cannot be read, so it cannot be shown to be {}; evaluate the exported checkpoint again",
                    e.display(),
                    cfg_path.display(),
                    ck.display()
                )
            })?;
            tracing::warn!(
                "--eval {}: {} records no weights_sha256; comparing the weights of its checkpoint {evaluated} as they are now",
                e.display(),
                cfg_path.display()
            );
            now
        }
    };
    if recorded != sha {
        bail!(
            "--eval {} is an evaluation of other weights: {evaluated} with sha256 {recorded}, not the exported {} with sha256 {sha}; \
             evaluate this checkpoint (`vla eval --checkpoint {}`) and pass that directory",
            e.display(),
            ck.display(),
            ck.display()
        );
    }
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
    lean_render: bool,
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

/// `training.png` of the exported checkpoint: the run's curves up to its step, drawn now from
/// `metrics.jsonl` (and `selection.json`). A plot the run left behind shows the run as it was
/// when drawn, not the exported step. An export of an export keeps the one it has.
fn plot_training(ck: &Path, run_dir: &Path, step: Option<usize>, to: &Path) -> Result<()> {
    let metrics = run_dir.join("metrics.jsonl");
    let Ok(text) = std::fs::read_to_string(&metrics) else {
        if ck.join("training.png").is_file() {
            copy(&ck.join("training.png"), to)?;
        }
        return Ok(());
    };
    let mut c = parse_metrics(&text).with_context(|| metrics.display().to_string())?;
    if let Some(s) = step {
        for series in [&mut c.loss, &mut c.val_loss, &mut c.accuracy, &mut c.val_accuracy, &mut c.lr] {
            series.retain(|p| p.0 <= s as u64);
        }
    }
    if c.loss.is_empty() {
        return Ok(());
    }
    let sel = std::fs::read_to_string(run_dir.join("selection.json")).ok().and_then(|t| parse_selection(&t).ok());
    let title = match step {
        Some(s) => format!("{} (exported step {s})", run_dir.display()),
        None => run_dir.display().to_string(),
    };
    training_plot(to, &title, &c, sel.as_ref()).with_context(|| format!("drawing {}", to.display()))?;
    Ok(())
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

fn copy(from: &Path, to: &Path) -> Result<()> {
    crate::rundir::fault_point(&to.display().to_string());
    std::fs::copy(from, to).with_context(|| format!("copying {} to {}", from.display(), to.display()))?;
    Ok(())
}

fn dir_bytes(d: &Path) -> u64 {
    std::fs::read_dir(d)
        .map(|it| it.flatten().filter_map(|e| e.metadata().ok()).filter(|m| m.is_file()).map(|m| m.len()).sum())
        .unwrap_or(0)
}

/// Where `publish` keeps the previous export while the new one is renamed in.
fn aside(parent: &Path, name: &str) -> PathBuf {
    parent.join(format!(".{name}.old-export"))
}

/// Replaces `out` with the complete `tmp`: the old export is moved aside, the new one renamed
/// in, and only then the old one removed. A kill between the two renames leaves no `out` and
/// the old export aside, which [`finish_interrupted_publish`] puts back.
fn publish(tmp: &Path, out: &Path, parent: &Path, name: &str) -> Result<()> {
    let old = aside(parent, name);
    if out.exists() {
        if old.exists() {
            remove_export(&old)?;
        }
        std::fs::rename(out, &old).with_context(|| format!("moving {} aside to {}", out.display(), old.display()))?;
        crate::rundir::fault_point("between the renames of an export");
    }
    if let Err(e) = std::fs::rename(tmp, out) {
        if old.exists() {
            std::fs::rename(&old, out).ok();
        }
        return Err(e).with_context(|| format!("renaming {} to {}", tmp.display(), out.display()));
    }
    if old.exists() {
        remove_export(&old)?;
    }
    Ok(())
}

/// An export cut between `publish`'s renames: the previous export is put back when the new
/// one never arrived, and removed when it did.
fn finish_interrupted_publish(out: &Path, parent: &Path, name: &str) -> Result<()> {
    let old = aside(parent, name);
    if !old.is_dir() || kind_of(&old) != Some(Kind::Export) {
        return Ok(());
    }
    if out.exists() {
        tracing::warn!("removing {}, the previous export an interrupted `vla export` left aside", old.display());
        remove_export(&old)
    } else {
        tracing::warn!(
            "{}: an interrupted `vla export` left the previous export aside; putting it back",
            out.display()
        );
        std::fs::rename(&old, out).with_context(|| format!("restoring {} from {}", out.display(), old.display()))
    }
}

/// Removes a directory only when it is an export (what `publish` moved aside).
fn remove_export(dir: &Path) -> Result<()> {
    if kind_of(dir) != Some(Kind::Export) {
        bail!("{} is in the way and is not an export; move it and export again", dir.display());
    }
    std::fs::remove_dir_all(dir).with_context(|| format!("removing {}", dir.display()))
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
    s.push_str(&format!(
        "| render protocol | fast_render = {}, lean_render = {}, {} px |\n",
        p.fast_render, p.lean_render, p.image_size
    ));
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
