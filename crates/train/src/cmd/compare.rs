//! `vla compare --exposed runs/lt/eval --reference runs/full/eval [--out DIR]`: the paper's
//! phase-wise failure analysis (§III-D) of two evaluations — Table 3 with the relative risk of
//! each phase per tail task (Eq. 5) and their geometric mean (Eq. 6), and the relative
//! degradation chart of Fig. 1. Writes `compare.json`, `compare.md` and `degradation.png`.
use crate::eval::compare::compare;
use crate::eval::plot::{bar_chart, Bar};
use crate::eval::read_summary;
use crate::eval::summary::EvalSummary;
use anyhow::{Context, Result};
use std::path::{Path, PathBuf};

#[derive(clap::Args, Debug, Clone)]
pub struct Args {
    /// The exposed group's evaluation (a `vla eval --out` directory or its eval.json), e.g. LT.
    #[arg(long)]
    pub exposed: PathBuf,
    /// The reference group's evaluation, e.g. FULL.
    #[arg(long)]
    pub reference: PathBuf,
    /// Where to write the comparison (default: the exposed evaluation's directory).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// An evaluation compared with itself (the same directory, or a copy of its `eval.json`) has
/// every relative risk at 100 % by construction: that is no finding, so it is refused.
fn refuse_same(a: &Args, exposed: &EvalSummary, reference: &EvalSummary) -> Result<()> {
    let file = |p: &Path| {
        let f = if p.is_dir() { p.join("eval.json") } else { p.to_path_buf() };
        std::fs::canonicalize(&f).unwrap_or(f)
    };
    let same_file = file(&a.exposed) == file(&a.reference);
    if same_file || serde_json::to_value(exposed).ok() == serde_json::to_value(reference).ok() {
        anyhow::bail!(
            "--exposed {} and --reference {} are {} evaluation: every relative risk would be 100 % by construction; \
             compare two different evaluations (e.g. --exposed runs/lt/eval --reference runs/full/eval)",
            a.exposed.display(),
            a.reference.display(),
            if same_file { "the same" } else { "copies of one" }
        );
    }
    Ok(())
}

pub fn run(a: Args) -> Result<()> {
    let exposed = read_summary(&a.exposed)?;
    let reference = read_summary(&a.reference)?;
    refuse_same(&a, &exposed, &reference)?;
    for (s, p) in [(&exposed, &a.exposed), (&reference, &a.reference)] {
        if s.failed + s.missing > 0 {
            tracing::warn!(
                "{}: {} of {} planned episodes did not run; its figures leave them out",
                p.display(),
                s.failed + s.missing,
                s.planned
            );
        }
    }
    let c = compare(&exposed, &reference, &a.exposed.display().to_string(), &a.reference.display().to_string());
    anyhow::ensure!(!c.rows.is_empty(), "{} and {} share no task", a.exposed.display(), a.reference.display());
    let out = a.out.clone().unwrap_or_else(|| {
        if a.exposed.is_dir() {
            a.exposed.clone()
        } else {
            a.exposed.parent().map(PathBuf::from).unwrap_or_default()
        }
    });
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    crate::rundir::write_json(&out.join("compare.json"), &c)?;
    let md = c.to_markdown();
    crate::rundir::write_atomic(&out.join("compare.md"), md.as_bytes())?;
    let bars: Vec<Bar> = c
        .rows
        .iter()
        .filter_map(|r| {
            r.degradation.map(|d| Bar { label: r.label.clone(), value: 100.0 * d, interval: None, group: r.group })
        })
        .collect();
    let mut wrote = vec![out.join("compare.json"), out.join("compare.md")];
    if bars.is_empty() {
        tracing::warn!("no task has a reference success rate above zero: no degradation chart");
    } else {
        let lo = bars.iter().map(|b| b.value).fold(0.0f64, f64::min);
        let hi = bars.iter().map(|b| b.value).fold(100.0f64, f64::max);
        let png = out.join("degradation.png");
        bar_chart(
            &png,
            "relative degradation of the success rate, (ref - exposed) / ref",
            "degradation (%)",
            &bars,
            (lo - 10.0, hi + 10.0),
        )?;
        wrote.push(png);
    }
    println!("{md}");
    println!("wrote {}", wrote.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", "));
    Ok(())
}
