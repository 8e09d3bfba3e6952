//! `vla report --run full=runs/full/eval --run lt=runs/lt/eval --run apa=runs/apa/eval --out
//! docs/results [--timings runs/headline/timings.jsonl] [--fill docs/results.md]`: the paper's
//! headline results (Table 3 and §III-D's relative risks, Fig. 1, Fig. 2, Fig. 4) from `vla eval`
//! directories named by experiment, with the paper's values beside ours and a verdict per
//! finding; see `report`. Writes `<out>/<section>.md`, the figures as PNG and `<out>/README.md`.
use crate::report::{self, timings::Timings, Runs};
use anyhow::{Context, Result};
use std::path::PathBuf;

#[derive(clap::Args, Debug, Clone)]
pub struct Args {
    /// NAME=DIR: a `vla eval --out` directory (or its eval.json) named by experiment; repeatable.
    /// `full`, `lt` and `apa` fill Table 3 and the figures; other names (e.g. resample_q075) appear in the overview
    #[arg(long = "run", value_name = "NAME=DIR")]
    pub runs: Vec<String>,
    /// Output directory of the tables and PNGs
    #[arg(long, default_value = "docs/results")]
    pub out: PathBuf,
    /// The step log of scripts/experiments/headline.sh (JSON lines), for the compute table
    #[arg(long)]
    pub timings: Option<PathBuf>,
    /// A markdown file whose `<!-- vla-report:NAME -->` ... `<!-- /vla-report:NAME -->` blocks are replaced by the generated sections
    #[arg(long)]
    pub fill: Option<PathBuf>,
}

pub fn run(a: Args) -> Result<()> {
    let runs = Runs::load(&a.runs)?;
    if runs.0.is_empty() {
        tracing::warn!("no --run given: the report shows the paper's values only, every run of ours as missing");
    }
    for r in &runs.0 {
        let s = &r.summary;
        if s.failed + s.missing > 0 {
            tracing::warn!(
                "{} ({}): {} of {} planned episodes did not run; its figures leave them out",
                r.name,
                r.path.display(),
                s.failed + s.missing,
                s.planned
            );
        }
    }
    let timings = a.timings.as_deref().map(Timings::load).transpose()?;
    let sections = report::build(&runs, timings.as_ref());
    let wrote = report::write(&a.out, &sections)?;
    if let Some(f) = &a.fill {
        let text = std::fs::read_to_string(f).with_context(|| format!("reading {} (--fill)", f.display()))?;
        let filled = report::fill::fill(&text, &sections, &report::fill::relative_dir(f, &a.out), f)?;
        crate::rundir::write_atomic(f, filled.as_bytes())?;
        println!("filled {}", f.display());
    }
    for s in &sections {
        println!("## {}\n\n{}", s.title, s.body);
    }
    println!("wrote {}", wrote.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", "));
    Ok(())
}
