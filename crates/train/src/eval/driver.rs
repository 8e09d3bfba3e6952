//! One evaluation end to end, on an output directory: check the directory's settings, skip the
//! episodes already recorded, run the rest, and write the report — `eval.json` (everything, read
//! by `vla compare`), `eval.md` (the table) and `success.png` (the bar chart).
use super::error::{EvalError, Result};
use super::plan::Plan;
use super::plot::{bar_chart, Bar};
use super::policy::PolicySource;
use super::record::{EpisodeLog, Manifest};
use super::runner::{run_jobs, RunOptions, RunReport};
use super::summary::{summarize, EvalSummary};
use data::analysis::groups::Grouping;
use std::path::Path;

#[derive(Debug, Clone)]
pub struct EvalSettings {
    pub plan: Plan,
    pub run: RunOptions,
    pub manifest: Manifest,
    /// Run again the episodes whose earlier attempt failed with an error.
    pub retry_errors: bool,
}

/// The result of [`evaluate`].
pub struct Evaluated {
    pub summary: EvalSummary,
    pub report: RunReport,
    /// Episodes of the plan recorded by earlier runs and skipped now.
    pub skipped: usize,
}

/// Runs the pending episodes of `s.plan` with `source` and writes the report into `s.run.out`.
pub fn evaluate(s: &EvalSettings, source: &dyn PolicySource, grouping: &Grouping) -> Result<Evaluated> {
    let out = &s.run.out;
    std::fs::create_dir_all(out).map_err(EvalError::io(out))?;
    s.manifest.write_or_check(&out.join("eval_config.json"))?;
    let log = EpisodeLog::open(&out.join("episodes.jsonl"))?;
    let mut pending = Vec::new();
    let mut skipped = 0;
    for j in &s.plan.jobs {
        match log.get(&s.plan.key(j)) {
            Some(r) if r.error.is_none() || !s.retry_errors => skipped += 1,
            _ => pending.push(j.clone()),
        }
    }
    tracing::info!(
        "{} episodes planned, {skipped} already recorded in {}, {} to run",
        s.plan.jobs.len(),
        log.path().display(),
        pending.len()
    );
    let report =
        if pending.is_empty() { RunReport::default() } else { run_jobs(&s.plan, pending, source, &log, &s.run)? };
    let summary =
        summarize(&s.plan, &log.records(), grouping, &s.manifest, &|id| source.prompt(id), Some(report.clone()));
    write_report(out, &summary)?;
    Ok(Evaluated { summary, report, skipped })
}

/// Writes `eval.json`, `eval.md` and `success.png` into `out`.
pub fn write_report(out: &Path, summary: &EvalSummary) -> Result<()> {
    let json = out.join("eval.json");
    let bytes = serde_json::to_vec_pretty(summary).map_err(|e| EvalError::Parse {
        path: json.clone(),
        line: None,
        message: e.to_string(),
    })?;
    write(&json, &bytes)?;
    write(&out.join("eval.md"), summary.to_markdown().as_bytes())?;
    let bars: Vec<Bar> = summary
        .tasks
        .iter()
        .filter_map(|t| {
            t.success_rate.map(|v| Bar {
                label: t.label.clone(),
                value: 100.0 * v,
                interval: t.ci95.map(|[a, b]| (100.0 * a, 100.0 * b)),
                group: t.group,
            })
        })
        .collect();
    if bars.is_empty() {
        tracing::warn!("no finished episodes: {} has no chart", out.join("success.png").display());
        return Ok(());
    }
    let title = format!(
        "success per task, policy {}, {} seeds x {} episodes (Wilson 95% CI)",
        summary.manifest.policy,
        summary.seeds.len(),
        summary.episodes_per_seed
    );
    bar_chart(&out.join("success.png"), &title, "success rate (%)", &bars, (0.0, 105.0))
}

fn write(path: &Path, bytes: &[u8]) -> Result<()> {
    crate::rundir::write_atomic(path, bytes)
        .map_err(|e| EvalError::Io { path: path.to_path_buf(), error: std::io::Error::other(format!("{e:#}")) })
}

/// Reads an `eval.json` (or the one in a directory).
pub fn read_summary(path: &Path) -> Result<EvalSummary> {
    let file = if path.is_dir() { path.join("eval.json") } else { path.to_path_buf() };
    let text = std::fs::read_to_string(&file).map_err(EvalError::io(&file))?;
    let s: EvalSummary = serde_json::from_str(&text).map_err(|e| EvalError::Parse {
        path: file.clone(),
        line: None,
        message: format!("{e} (not an eval.json written by `vla eval`?)"),
    })?;
    if s.version != super::summary::SUMMARY_VERSION {
        return Err(EvalError::Parse {
            path: file,
            line: None,
            message: format!("version {} (this program reads version {})", s.version, super::summary::SUMMARY_VERSION),
        });
    }
    Ok(s)
}
