//! A verdict per headline finding of the paper (§I Fig. 1, §III-D, §V-A Fig. 4): confirmed,
//! refuted, inconclusive at our sample size, or premise absent, decided by 95% intervals only.
//! Every interval is a two-level bootstrap (`seeded`, `data::analysis::bootstrap`): training
//! seeds of each condition (a `--run` name given more than once), then the episodes within each,
//! so a verdict speaks for the recipe as far as the seeds given allow, not only for one policy.
//!
//! 1. LT degrades the tail, and more than the head (Fig. 1): the tail's degradation interval
//!    lies above 0 and above the head's → confirmed; the tail's lies below
//!    the head's, or entirely at or below 0 → refuted. A tail that merely beats a head which
//!    *improved* under LT is not the paper's finding: it stays inconclusive while the tail's own
//!    interval holds 0.
//! 2. LT raises the tail's approach-phase failure risk (RR_appr 400.89 % > 100 %): Eq. 6's
//!    interval above 100 % → confirmed, below → refuted; no approach failure on the tail in any
//!    evaluation of FULL or LT → premise absent (the risk has nothing to measure).
//! 3. The approach phase carries more of the extra risk than execution (400.89 % vs 164.34 %):
//!    the interval of RR_appr / RR_exec above 1 → confirmed, below → refuted; premise absent as
//!    in 2 for either phase.
//! 4. APA beats LT over all tasks (36.1 % vs 26.5 %): the interval of the difference above 0 →
//!    confirmed, below 0 → refuted.
//! 5. APA beats LT on head and on tail: both intervals above 0 → confirmed; either below 0 →
//!    refuted.
//!
//! Anything else is inconclusive; a finding whose runs were not given is "not run". Finding 1
//! compares two intervals by non-overlap, a conservative rule (it misses some real differences,
//! never the reverse).
use super::seeded::{self, frame_of, Frame};
use super::{Runs, Section};
use data::analysis::bootstrap::Estimate;
use data::analysis::groups::Group;
use data::analysis::stats::{Phase, PhaseCounts};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    Confirmed,
    Refuted,
    Inconclusive,
    PremiseAbsent,
    NotRun,
}

impl Verdict {
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Confirmed => "confirmed",
            Self::Refuted => "refuted",
            Self::Inconclusive => "inconclusive at this sample size",
            Self::PremiseAbsent => "premise absent",
            Self::NotRun => "not run",
        }
    }
}

#[derive(Debug, Clone)]
pub struct Finding {
    pub claim: &'static str,
    pub paper: String,
    pub ours: String,
    /// The statistic of each training seed of each condition (the others pooled).
    pub per_seed: String,
    pub verdict: Verdict,
}

type Ci = (f64, (f64, f64));

fn ci(e: Estimate) -> Ci {
    (e.value, (e.lo, e.hi))
}

/// `a` above `b` with no overlap → Confirmed, below → Refuted.
fn above(a: Ci, b: Ci) -> Verdict {
    if a.1 .0 > b.1 .1 {
        Verdict::Confirmed
    } else if a.1 .1 < b.1 .0 {
        Verdict::Refuted
    } else {
        Verdict::Inconclusive
    }
}

/// Finding 1: the tail degrades (interval above 0) and more than the head (above its interval).
fn tail_degrades_more(tail: Ci, head: Ci) -> Verdict {
    match (above_value(tail, 0.0), above(tail, head)) {
        (Verdict::Confirmed, Verdict::Confirmed) => Verdict::Confirmed,
        (_, Verdict::Refuted) => Verdict::Refuted,
        _ if tail.1 .1 <= 0.0 => Verdict::Refuted,
        _ => Verdict::Inconclusive,
    }
}

fn above_value(a: Ci, v: f64) -> Verdict {
    above(a, (v, (v, v)))
}

fn fmt(x: Ci, unit: &str) -> String {
    format!("{:.1}{unit} ({:.1} to {:.1})", 100.0 * x.0, 100.0 * x.1 .0, 100.0 * x.1 .1)
}

type Stat = fn(&[Vec<PhaseCounts>], &[Group]) -> Option<f64>;

/// `name: a / b` for each condition of the frame, `stat` per training seed.
fn seeds_of(f: &Frame, names: &[&str], stat: impl Fn(&[Vec<PhaseCounts>], &[Group]) -> Option<f64> + Copy) -> String {
    names
        .iter()
        .enumerate()
        .map(|(i, n)| format!("{n}: {}", seeded::per_seed(f, i, stat)))
        .collect::<Vec<_>>()
        .join("; ")
}

fn not_run(claim: &'static str, paper: String, need: &str) -> Finding {
    Finding { claim, paper, ours: format!("needs {need}"), per_seed: String::new(), verdict: Verdict::NotRun }
}

fn premise_absent(claim: &'static str, paper: String, what: &str) -> Finding {
    let ours = format!("no {what} failure on the tail in any evaluation of `full` or `lt`");
    Finding { claim, paper, ours, per_seed: String::new(), verdict: Verdict::PremiseAbsent }
}

const FL: [&str; 2] = ["full", "lt"];
const LA: [&str; 2] = ["lt", "apa"];

fn finding_degradation(runs: &Runs) -> Finding {
    let claim = "LT degrades the tail, and more than the head (Fig. 1)";
    let paper = format!(
        "head {:.1} %, tail {:.1} % (from Table 3)",
        paper_deg(super::paper::HEAD),
        paper_deg(super::paper::TAIL)
    );
    let need = "`full` and `lt` with successes under FULL";
    let Some(f) = frame_of(runs, &FL) else { return not_run(claim, paper, need) };
    let head: Stat = |c, g| seeded::degradation(&c[1], &c[0], g, Group::Head);
    let tail: Stat = |c, g| seeded::degradation(&c[1], &c[0], g, Group::Tail);
    match seeded::estimate(&f, head).zip(seeded::estimate(&f, tail)) {
        Some((h, t)) => Finding {
            claim,
            paper,
            ours: format!("head {}, tail {}", fmt(ci(h), " %"), fmt(ci(t), " %")),
            per_seed: format!("tail {}", seeds_of(&f, &FL, tail)),
            verdict: tail_degrades_more(ci(t), ci(h)),
        },
        None => not_run(claim, paper, need),
    }
}

fn finding_rr(runs: &Runs, ratio: bool) -> Finding {
    let (claim, paper) = if ratio {
        (
            "the extra risk is concentrated in the approach phase (RR_appr > RR_exec)",
            format!("{:.2} % vs {:.2} %", super::paper::RR_APPR_PCT, super::paper::RR_EXEC_PCT),
        )
    } else {
        (
            "LT raises the tail's approach-failure risk (RR_appr > 100 %)",
            format!("RR_appr {:.2} %", super::paper::RR_APPR_PCT),
        )
    };
    let Some(f) = frame_of(runs, &FL) else { return not_run(claim, paper, "`full` and `lt`") };
    if seeded::no_tail_failures(&f, Phase::Approach) {
        return premise_absent(claim, paper, "approach");
    }
    if ratio && seeded::no_tail_failures(&f, Phase::Execution) {
        return premise_absent(claim, paper, "execution");
    }
    let appr: Stat = |c, g| seeded::tail_rr(&c[1], &c[0], g, Phase::Approach);
    let exec: Stat = |c, g| seeded::tail_rr(&c[1], &c[0], g, Phase::Execution);
    let quotient: Stat = |c, g| {
        let a = seeded::tail_rr(&c[1], &c[0], g, Phase::Approach)?;
        Some(a / seeded::tail_rr(&c[1], &c[0], g, Phase::Execution)?)
    };
    let stat = if ratio { quotient } else { appr };
    let Some(e) = seeded::estimate(&f, stat) else {
        return not_run(claim, paper, "`full` and `lt` with tail trials in both phases");
    };
    let ours = if ratio {
        let a = seeded::estimate(&f, appr).map_or("-".into(), |a| fmt(ci(a), " %"));
        let x = seeded::estimate(&f, exec).map_or("-".into(), |x| fmt(ci(x), " %"));
        format!("{a} vs {x}; ratio {:.2} ({:.2} to {:.2})", e.value, e.lo, e.hi)
    } else {
        format!("RR_appr {}", fmt(ci(e), " %"))
    };
    Finding { claim, paper, ours, per_seed: seeds_of(&f, &FL, stat), verdict: above_value(ci(e), 1.0) }
}

/// APA − LT success of group `g` (`None`: all tasks) on counts of [`LA`] (`c[0]` LT, `c[1]` APA).
fn gain(c: &[Vec<PhaseCounts>], groups: &[Group], g: Option<Group>) -> Option<f64> {
    Some(seeded::success(&c[1], groups, g)? - seeded::success(&c[0], groups, g)?)
}

/// APA − LT success of group `g` (`None`: all tasks) on a frame of [`LA`].
pub(super) fn apa_gain(f: &Frame, g: Option<Group>) -> Option<Estimate> {
    seeded::estimate(f, move |c, gr| gain(c, gr, g))
}

fn findings_apa(runs: &Runs) -> [Finding; 2] {
    let claim_all = "APA beats the LT baseline over all tasks (Fig. 4)";
    let paper_all = format!(
        "{:.1} % vs {:.1} % (+{:.1} pp)",
        super::paper::FIG4_APA_PCT,
        super::paper::FIG4_LT_PCT,
        super::paper::FIG4_APA_PCT - super::paper::FIG4_LT_PCT
    );
    let claim_groups = "APA improves both head and tail (Fig. 4)";
    let paper_groups = "both better (§V-A, no numbers)".to_string();
    let Some(f) = frame_of(runs, &LA) else {
        return [
            not_run(claim_all, paper_all, "`lt` and `apa`"),
            not_run(claim_groups, paper_groups, "`lt` and `apa`"),
        ];
    };
    let per_seed = format!("APA − LT {}", seeds_of(&f, &LA, |c, g| gain(c, g, None)));
    let first = match apa_gain(&f, None) {
        Some(d) => Finding {
            claim: claim_all,
            paper: paper_all,
            ours: format!("APA − LT {}", fmt(ci(d), " pp")),
            per_seed: per_seed.clone(),
            verdict: above_value(ci(d), 0.0),
        },
        None => not_run(claim_all, paper_all, "`lt` and `apa`"),
    };
    let second = match apa_gain(&f, Some(Group::Head)).zip(apa_gain(&f, Some(Group::Tail))) {
        Some((h, t)) => {
            let verdict = match (above_value(ci(h), 0.0), above_value(ci(t), 0.0)) {
                (Verdict::Confirmed, Verdict::Confirmed) => Verdict::Confirmed,
                (Verdict::Refuted, _) | (_, Verdict::Refuted) => Verdict::Refuted,
                _ => Verdict::Inconclusive,
            };
            Finding {
                claim: claim_groups,
                paper: paper_groups,
                ours: format!("head {}, tail {}", fmt(ci(h), " pp"), fmt(ci(t), " pp")),
                per_seed,
                verdict,
            }
        }
        None => not_run(claim_groups, paper_groups, "`lt` and `apa`"),
    };
    [first, second]
}

pub fn findings(runs: &Runs) -> Vec<Finding> {
    let mut v = vec![finding_degradation(runs), finding_rr(runs, false), finding_rr(runs, true)];
    v.extend(findings_apa(runs));
    v
}

fn paper_deg(r: std::ops::Range<usize>) -> f64 {
    super::paper::group_degradation_pct(r)
}

/// The verdict table of one layout's runs (named by condition alone).
fn table(runs: &Runs) -> String {
    let seeds: Vec<String> = runs.0.iter().map(|r| format!("`{}` {}", r.name, r.seeds.len())).collect();
    let mut o = format!("Training seeds per condition: {}.\n\n", seeds.join(", "));
    o += "| finding | paper | ours (two-level 95% CI) | per training seed (%) | verdict |\n|---|---|---|---|---|\n";
    for f in findings(runs) {
        o += &format!("| {} | {} | {} | {} | **{}** |\n", f.claim, f.paper, f.ours, f.per_seed, f.verdict.as_str());
    }
    o
}

/// A heading for layout `tag`.
pub fn layout_title(tag: &str) -> String {
    if tag.is_empty() {
        "Clean layouts (LIBERO's own init states)".into()
    } else {
        format!("Perturbed layouts: `{tag}` (runs named `…@{tag}`)")
    }
}

/// One verdict table per layout given (clean first), then the rules.
pub fn section(runs: &Runs) -> Section {
    let tags = runs.layout_tags();
    let mut o = String::new();
    for tag in if tags.is_empty() { vec![String::new()] } else { tags } {
        o += &format!("## {}\n\n{}\n", layout_title(&tag), table(&runs.layout(&tag)));
    }
    o += "Rules: a finding is confirmed when our 95% interval(s) lie entirely on the paper's side, refuted when entirely on the other side, premise absent when the failures it is about never occur (no tail failure of that phase in any evaluation of FULL or LT), and inconclusive otherwise. Intervals: a two-level percentile bootstrap (2,000 replicates, fixed seed): each condition's training seeds (a `--run` name given more than once) drawn with replacement, then each drawn seed's episodes of every task; degradation, Eq. 6's geometric mean and APA − LT are recomputed on every replicate. With one seed per condition the interval covers the episodes only, and a verdict holds for those trained policies, not for the recipe: two trainings of one recipe differ by tens of points on single tail tasks (docs/results.md). The per-seed column gives each seed's value with the other conditions pooled.\n";
    Section { name: "verdicts", title: "Verdict per finding", body: o, chart: None }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_tail_must_degrade_itself_not_only_beat_an_improved_head() {
        // A measured case (LT vs the reference FULL policy): head -16.5 % (-27.3 to -6.7),
        // tail 6.7 % (-1.8 to 14.4): the tail's interval holds 0.
        assert_eq!(tail_degrades_more((0.067, (-0.018, 0.144)), (-0.165, (-0.273, -0.067))), Verdict::Inconclusive);
        // The paper's shape: tail 65.6 %, head 26.6 %, tight intervals.
        assert_eq!(tail_degrades_more((0.656, (0.6, 0.7)), (0.266, (0.2, 0.3))), Verdict::Confirmed);
        // Tail degraded but not more than the head, or not at all.
        assert_eq!(tail_degrades_more((0.1, (0.05, 0.15)), (0.5, (0.4, 0.6))), Verdict::Refuted);
        assert_eq!(tail_degrades_more((-0.1, (-0.2, -0.01)), (-0.1, (-0.2, 0.0))), Verdict::Refuted);
        assert_eq!(tail_degrades_more((0.3, (0.1, 0.5)), (0.2, (0.0, 0.4))), Verdict::Inconclusive);
    }
}
