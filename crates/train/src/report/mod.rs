//! `vla report`: the paper's headline results from `vla eval` directories named by experiment,
//! each beside the paper's published values (`paper`): Table 3 with the relative risks of
//! §III-D (`table3`), Fig. 1, Fig. 2 and Fig. 4 (`figures`), a verdict per finding with 95%
//! intervals (`verdict`), and the wall time of each step of `scripts/experiments/headline.sh`
//! (`timings`). The figures of one evaluation (p_appr, p_exec, success, CIs) come from its
//! `eval.json` as `vla eval` computed them, the relative risks from `eval::compare`.
//!
//! Runs play their role by name: `full` (LIBERO-Core-FULL, the reference of Table 3), `lt`
//! (LIBERO-Core-LT, the exposed group and the baseline of Fig. 4) and `apa`. Any other name
//! (e.g. `resample_q075`) appears in the overview beside the paper's overall number for it. A
//! run that was not given is reported as missing; its numbers are never filled in.
//!
//! Group rows (head, tail, all) pool the episodes of their tasks: with the same number of
//! episodes per task this is the paper's mean over tasks, and it gives the Wilson interval.
pub mod figures;
pub mod fill;
pub mod paper;
pub mod table3;
pub mod timings;
pub mod verdict;

use crate::eval::grouped::Grouped;
use crate::eval::summary::EvalSummary;
use crate::eval::EvalError;
use data::analysis::groups::Group;
use data::analysis::stats::{wilson_95, PhaseCounts};
use std::path::{Path, PathBuf};
use thiserror::Error;

#[derive(Debug, Error)]
pub enum ReportError {
    #[error("--run {0:?}: expected NAME=DIR, a `vla eval --out` directory or its eval.json named by experiment, e.g. lt=runs/lt/eval")]
    RunArg(String),
    #[error("--run {0}: the name is given twice")]
    Duplicate(String),
    #[error(transparent)]
    Eval(#[from] EvalError),
    /// A malformed input file (timings log, the markdown to fill).
    #[error("{path}{}: {message}", line.map(|l| format!(" line {l}")).unwrap_or_default())]
    Parse { path: PathBuf, line: Option<usize>, message: String },
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("writing {path}: {message}")]
    Write { path: PathBuf, message: String },
}

pub type Result<T> = std::result::Result<T, ReportError>;

/// One evaluation, named by its experiment.
#[derive(Debug, Clone)]
pub struct Run {
    pub name: String,
    pub path: PathBuf,
    pub summary: EvalSummary,
}

/// The evaluations given, in command-line order.
#[derive(Debug, Clone, Default)]
pub struct Runs(pub Vec<Run>);

impl Runs {
    pub fn get(&self, name: &str) -> Option<&Run> {
        self.0.iter().find(|r| r.name == name)
    }

    /// `NAME=PATH` arguments, each read with `eval::read_summary`.
    pub fn load(args: &[String]) -> Result<Self> {
        let mut runs = Vec::new();
        for a in args {
            let (name, path) = parse_run_arg(a)?;
            if runs.iter().any(|r: &Run| r.name == name) {
                return Err(ReportError::Duplicate(name));
            }
            let summary = crate::eval::read_summary(&path)?;
            runs.push(Run { name, path, summary });
        }
        Ok(Self(runs))
    }

    /// A "missing" note for the names of `want` that were not given (`None`: all given).
    pub fn missing(&self, want: &[&str]) -> Option<String> {
        let m: Vec<&str> = want.iter().copied().filter(|n| self.get(n).is_none()).collect();
        if m.is_empty() {
            return None;
        }
        let names = m.iter().map(|n| format!("`{n}`")).collect::<Vec<_>>().join(" and ");
        let args = m.iter().map(|n| format!("--run {n}=runs/{n}/eval")).collect::<Vec<_>>().join(" ");
        Some(format!(
            "**Missing:** no evaluation was given for {names} (`vla report {args} ...`); no number of ours is shown for {}.\n\n",
            if m.len() == 1 { "it" } else { "them" }
        ))
    }
}

/// `name=path` → (name, path).
pub fn parse_run_arg(s: &str) -> Result<(String, PathBuf)> {
    match s.split_once('=') {
        Some((n, p)) if !n.trim().is_empty() && !p.trim().is_empty() => {
            Ok((n.trim().to_string(), PathBuf::from(p.trim())))
        }
        _ => Err(ReportError::RunArg(s.to_string())),
    }
}

/// Summed phase counts of a run's tasks in `group` (`None`: every task).
pub fn pooled(s: &EvalSummary, group: Option<Group>) -> PhaseCounts {
    let mut c = PhaseCounts::default();
    for t in s.tasks.iter().filter(|t| group.is_none_or(|g| t.group == g)) {
        c.n_appr += t.counts.n_appr;
        c.n_exec += t.counts.n_exec;
        c.n_succ += t.counts.n_succ;
    }
    c
}

/// `56.7 (45.1–67.3)`: a success rate in % with its Wilson 95% interval.
pub fn rate_ci(c: &PhaseCounts) -> String {
    match c.success_rate() {
        Some(p) => {
            let (lo, hi) = wilson_95(c.n_succ, c.total());
            format!("{:.1} ({:.1}–{:.1})", 100.0 * p, 100.0 * lo, 100.0 * hi)
        }
        None => "-".into(),
    }
}

/// One generated part of the report: `<name>.md` (and `<name>.png` with a chart).
pub struct Section {
    pub name: &'static str,
    pub title: &'static str,
    pub body: String,
    pub chart: Option<Grouped<'static>>,
}

/// Every section `vla report` writes, in order.
pub fn build(runs: &Runs, timings: Option<&timings::Timings>) -> Vec<Section> {
    let mut v = vec![
        figures::overview(runs),
        table3::table3(runs),
        figures::fig1(runs),
        figures::fig2(runs),
        figures::fig4(runs),
        verdict::section(runs),
    ];
    v.push(match timings {
        Some(t) => t.section(),
        None => Section {
            name: "compute",
            title: "Compute per step",
            body: "No timings log was given (`vla report --timings runs/headline/timings.jsonl`).\n".into(),
            chart: None,
        },
    });
    v
}

/// Writes `<out>/<name>.md` (and `.png`) for every section and `<out>/README.md` linking them;
/// returns the files written.
pub fn write(out: &Path, sections: &[Section]) -> Result<Vec<PathBuf>> {
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |source| ReportError::Io { path, source }
    };
    std::fs::create_dir_all(out).map_err(io(out))?;
    let mut wrote = Vec::new();
    let mut index = String::from("# Results (generated by `vla report`)\n\n");
    for s in sections {
        let mut md = format!("# {}\n\n{}", s.title, s.body);
        if let Some(chart) = &s.chart {
            let png = out.join(format!("{}.png", s.name));
            chart.draw(&png)?;
            md += &format!("\n![{}]({}.png)\n", s.title, s.name);
            wrote.push(png);
        }
        let p = out.join(format!("{}.md", s.name));
        crate::rundir::write_atomic(&p, md.as_bytes())
            .map_err(|e| ReportError::Write { path: p.clone(), message: format!("{e:#}") })?;
        index += &format!("- [{}]({}.md)\n", s.title, s.name);
        wrote.push(p);
    }
    let p = out.join("README.md");
    crate::rundir::write_atomic(&p, index.as_bytes())
        .map_err(|e| ReportError::Write { path: p.clone(), message: format!("{e:#}") })?;
    wrote.push(p);
    Ok(wrote)
}

#[cfg(test)]
pub(crate) mod tests;
