//! Clean and perturbed layouts side by side (paper §III-D's phase analysis under LIBERO-PRO's
//! perturbations): per layout, the success of FULL, LT and APA, the tail's phase failure rates
//! (Eq. 3 p_appr = n_appr / N, Eq. 4 p_exec = n_exec / (n_exec + n_succ)) under FULL and LT, Eq. 6's
//! relative risks of LT against FULL on the tail, and APA − LT. The paper's mechanism (the long
//! tail fails while approaching) needs approach failures to exist; on LIBERO's own layouts our
//! policies seldom have any, under perturbed ones they do, so the table shows where the question
//! can be asked at all. Every value pools a condition's training seeds; its interval is the
//! two-level bootstrap of `seeded`.
use super::seeded::{self, frame_of};
use super::verdict::layout_title;
use super::{Runs, Section};
use data::analysis::bootstrap::Estimate;
use data::analysis::groups::Group;
use data::analysis::stats::{Phase, PhaseCounts};

/// `12.3 (8.0–17.1)`: an estimate and its interval in % (a ratio of 1.23 reads 123.0).
fn cell(e: Option<Estimate>) -> String {
    e.map_or("-".into(), |e| format!("{:.1} ({:.1}–{:.1})", 100.0 * e.value, 100.0 * e.lo, 100.0 * e.hi))
}

/// A condition's success over all tasks.
fn success(runs: &Runs, name: &str) -> String {
    let Some(f) = frame_of(runs, &[name]) else { return "-".into() };
    cell(seeded::estimate(&f, |c, g| seeded::success(&c[0], g, None)))
}

/// The tail's p_appr and p_exec of `name`, pooled over its seeds: `4.0 / 20.8`.
fn tail_phases(runs: &Runs, name: &str) -> String {
    let Some(f) = frame_of(runs, &[name]) else { return "-".into() };
    let c: PhaseCounts =
        seeded::group_counts(&data::analysis::bootstrap::pooled(&f.tables[0]), &f.groups, Some(Group::Tail));
    let pct = |x: Option<f64>| x.map_or("-".into(), |x| format!("{:.1}", 100.0 * x));
    format!("{} / {}", pct(c.p_appr()), pct(c.p_exec()))
}

fn rr(runs: &Runs, phase: Phase) -> String {
    let Some(f) = frame_of(runs, &["full", "lt"]) else { return "-".into() };
    if seeded::no_tail_failures(&f, phase) {
        return "no tail failures".into();
    }
    cell(seeded::estimate(&f, move |c, g| seeded::tail_rr(&c[1], &c[0], g, phase)))
}

fn apa_gain(runs: &Runs) -> String {
    let Some(f) = frame_of(runs, &["lt", "apa"]) else { return "-".into() };
    cell(super::verdict::apa_gain(&f, None))
}

/// One row per layout given.
pub fn section(runs: &Runs) -> Section {
    let mut o = String::from(
        "| layout | FULL success % | LT success % | APA success % | tail p_appr / p_exec %, FULL | tail p_appr / p_exec %, LT | RR_appr % (LT vs FULL, tail) | RR_exec % | APA − LT pp |\n|---|---|---|---|---|---|---|---|---|\n",
    );
    let tags = runs.layout_tags();
    for tag in &tags {
        let r = runs.layout(tag);
        o += &format!(
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
            layout_title(tag),
            success(&r, "full"),
            success(&r, "lt"),
            success(&r, "apa"),
            tail_phases(&r, "full"),
            tail_phases(&r, "lt"),
            rr(&r, Phase::Approach),
            rr(&r, Phase::Execution),
            apa_gain(&r),
        );
    }
    if tags.iter().all(|t| t.is_empty()) {
        o += "\nNo perturbed evaluation was given: name one by its layout, e.g. `--run full@swap=runs/full/eval_swap` for `vla eval --tasks core@swap`.\n";
    }
    o += "\nEach value pools the condition's training seeds, with a two-level 95% bootstrap interval (seeds, then episodes). Paper: RR_appr 400.89 %, RR_exec 164.34 % (clean LIBERO-Core, human demos).\n";
    Section { name: "layouts", title: "Clean and perturbed layouts side by side", body: o, chart: None }
}
