//! A verdict per headline finding of the paper (§I Fig. 1, §III-D, §V-A Fig. 4): confirmed,
//! refuted, or inconclusive at our sample size, decided by 95% intervals only:
//!
//! 1. LT degrades the tail, and more than the head (Fig. 1): the tail's degradation interval
//!    (Katz, pooled episodes) lies above 0 and above the head's → confirmed; the tail's lies below
//!    the head's, or entirely at or below 0 → refuted. A tail that merely beats a head which
//!    *improved* under LT is not the paper's finding: it stays inconclusive while the tail's own
//!    interval holds 0.
//! 2. LT raises the tail's approach-phase failure risk (RR_appr 400.89 % > 100 %): Eq. 6's
//!    interval above 100 % → confirmed, below → refuted.
//! 3. The approach phase carries more of the extra risk than execution (400.89 % vs 164.34 %):
//!    the two geometric-mean intervals do not overlap, RR_appr above → confirmed; below → refuted.
//! 4. APA beats LT over all tasks (36.1 % vs 26.5 %): Newcombe's interval of the difference
//!    above 0 → confirmed, below 0 → refuted.
//! 5. APA beats LT on head and on tail: both intervals above 0 → confirmed; either below 0 →
//!    refuted.
//!
//! Anything else is inconclusive; a finding whose runs were not given is "not run". Non-overlap
//! of two intervals is a conservative rule (it misses some real differences, never the reverse).
use super::figures::degradation;
use super::table3::gm_ci;
use super::{pooled, Runs, Section};
use crate::eval::compare::compare;
use data::analysis::groups::Group;
use data::analysis::stats::{difference_95, Phase};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    Confirmed,
    Refuted,
    Inconclusive,
    NotRun,
}

impl Verdict {
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Confirmed => "confirmed",
            Self::Refuted => "refuted",
            Self::Inconclusive => "inconclusive at this sample size",
            Self::NotRun => "not run",
        }
    }
}

#[derive(Debug, Clone)]
pub struct Finding {
    pub claim: &'static str,
    pub paper: String,
    pub ours: String,
    pub verdict: Verdict,
}

type Ci = (f64, (f64, f64));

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

fn apa_gain(runs: &Runs, g: Option<Group>) -> Option<Ci> {
    let (l, a) = (pooled(&runs.get("lt")?.summary, g), pooled(&runs.get("apa")?.summary, g));
    difference_95(a.n_succ, a.total(), l.n_succ, l.total())
}

pub fn findings(runs: &Runs) -> Vec<Finding> {
    let not_run = |claim, paper: String, need: &str| Finding {
        claim,
        paper,
        ours: format!("needs {need}"),
        verdict: Verdict::NotRun,
    };
    let mut v = Vec::new();
    let fl = runs.get("full").zip(runs.get("lt"));
    let claim = "LT degrades the tail, and more than the head (Fig. 1)";
    let paper = format!(
        "head {:.1} %, tail {:.1} % (from Table 3)",
        paper_deg(super::paper::HEAD),
        paper_deg(super::paper::TAIL)
    );
    v.push(
        match fl.and_then(|(f, l)| {
            let d = |g| degradation(&pooled(&l.summary, Some(g)), &pooled(&f.summary, Some(g)));
            d(Group::Head).zip(d(Group::Tail))
        }) {
            Some((h, t)) => Finding {
                claim,
                paper,
                ours: format!("head {}, tail {}", fmt(h, " %"), fmt(t, " %")),
                verdict: tail_degrades_more(t, h),
            },
            None => not_run(claim, paper, "`full` and `lt` with successes under FULL"),
        },
    );
    let c = fl.map(|(f, l)| compare(&l.summary, &f.summary, "lt", "full"));
    let (ga, ge) =
        c.as_ref().map(|c| (gm_ci(c, Phase::Approach).0, gm_ci(c, Phase::Execution).0)).unwrap_or((None, None));
    let claim = "LT raises the tail's approach-failure risk (RR_appr > 100 %)";
    let paper = format!("RR_appr {:.2} %", super::paper::RR_APPR_PCT);
    v.push(match ga {
        Some(a) => Finding { claim, paper, ours: format!("RR_appr {}", fmt(a, " %")), verdict: above_value(a, 1.0) },
        None => not_run(claim, paper, "`full` and `lt` (with tail approach trials)"),
    });
    let claim = "the extra risk is concentrated in the approach phase (RR_appr > RR_exec)";
    let paper = format!("{:.2} % vs {:.2} %", super::paper::RR_APPR_PCT, super::paper::RR_EXEC_PCT);
    v.push(match ga.zip(ge) {
        Some((a, e)) => {
            Finding { claim, paper, ours: format!("{} vs {}", fmt(a, " %"), fmt(e, " %")), verdict: above(a, e) }
        }
        None => not_run(claim, paper, "`full` and `lt` (with tail execution trials)"),
    });
    let claim = "APA beats the LT baseline over all tasks (Fig. 4)";
    let paper = format!(
        "{:.1} % vs {:.1} % (+{:.1} pp)",
        super::paper::FIG4_APA_PCT,
        super::paper::FIG4_LT_PCT,
        super::paper::FIG4_APA_PCT - super::paper::FIG4_LT_PCT
    );
    v.push(match apa_gain(runs, None) {
        Some(d) => {
            Finding { claim, paper, ours: format!("APA − LT {}", fmt(d, " pp")), verdict: above_value(d, 0.0) }
        }
        None => not_run(claim, paper, "`lt` and `apa`"),
    });
    let claim = "APA improves both head and tail (Fig. 4)";
    let paper = "both better (§V-A, no numbers)".to_string();
    v.push(match apa_gain(runs, Some(Group::Head)).zip(apa_gain(runs, Some(Group::Tail))) {
        Some((h, t)) => {
            let verdict = match (above_value(h, 0.0), above_value(t, 0.0)) {
                (Verdict::Confirmed, Verdict::Confirmed) => Verdict::Confirmed,
                (Verdict::Refuted, _) | (_, Verdict::Refuted) => Verdict::Refuted,
                _ => Verdict::Inconclusive,
            };
            Finding { claim, paper, ours: format!("head {}, tail {}", fmt(h, " pp"), fmt(t, " pp")), verdict }
        }
        None => not_run(claim, paper, "`lt` and `apa`"),
    });
    v
}

fn paper_deg(r: std::ops::Range<usize>) -> f64 {
    super::paper::group_degradation_pct(r)
}

pub fn section(runs: &Runs) -> Section {
    let mut o = String::from("| finding | paper | ours (95% CI) | verdict |\n|---|---|---|---|\n");
    for f in findings(runs) {
        o += &format!("| {} | {} | {} | **{}** |\n", f.claim, f.paper, f.ours, f.verdict.as_str());
    }
    o += "\nRules: a finding is confirmed when our 95% interval(s) lie entirely on the paper's side, refuted when entirely on the other side, and inconclusive otherwise; two estimates are compared by non-overlap of their intervals (conservative). Intervals: Katz (degradation, per-task RR), Eq. 6 on the log scale (geometric means), Newcombe hybrid score (APA − LT); group figures pool the episodes of their tasks. Each interval covers the evaluation episodes of one trained policy per condition (the runs `full`, `lt`, `apa`), not the spread between training runs of a condition (training seed, demo draw), which docs/results.md measures at tens of points on single tail tasks: a verdict holds for these trained policies, and for the recipe only as far as that spread allows.\n";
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
