//! Table 3 of the paper (§III-D, `tab:fullvslt`) from the `full` and `lt` evaluations: per task
//! p_appr (Eq. 3), p_exec both as Eq. 4's n_exec / (n_exec + n_succ) and as the n_exec / N the
//! paper prints, and the success rate ± over seeds, each beside the paper's value; then the
//! relative risk of each phase per tail task (Eq. 5) with Katz 95% intervals and its geometric
//! mean over the tail (Eq. 6) with the interval of `data::analysis::stats::geometric_mean_95`,
//! beside the paper's 400.89 % and 164.34 %. The RRs are `eval::compare`'s, and the section ends
//! with the `vla compare` table itself.
use super::paper::{self, Table3Cell, TABLE3_FULL, TABLE3_LT};
use super::{Runs, Section};
use crate::eval::compare::{compare, CompareRow, Comparison};
use crate::eval::summary::{pct, prob, EvalSummary, TaskSummary};
use data::analysis::groups::Group;
use data::analysis::stats::{geometric_mean_95, log_normal_95, phase_counts, risk_ratio, Phase};

/// A Table 3 row: what identifies the task in the evaluations and in the paper.
struct Row {
    label: String,
    index: Option<usize>,
    group: Group,
    task: Option<String>,
}

/// The tasks of the given evaluations (in order, the first run's first), else the paper's ten.
fn rows(sides: &[Option<&EvalSummary>]) -> Vec<Row> {
    let mut out: Vec<Row> = Vec::new();
    for s in sides.iter().flatten() {
        for t in &s.tasks {
            if !out.iter().any(|r| r.task.as_deref() == Some(t.clean_id())) {
                out.push(Row {
                    label: t.label.clone(),
                    index: t.index,
                    group: t.group,
                    task: Some(t.clean_id().to_string()),
                });
            }
        }
    }
    if out.is_empty() {
        let g = |i: usize| if paper::HEAD.contains(&i) { Group::Head } else { Group::Tail };
        out = (0..10)
            .map(|i| Row { label: format!("T{}", i + 1), index: Some(i + 1), group: g(i), task: None })
            .collect();
    }
    out
}

fn task<'a>(s: &'a EvalSummary, r: &Row) -> Option<&'a TaskSummary> {
    r.task.as_ref().and_then(|id| s.tasks.iter().find(|t| t.clean_id() == id))
}

fn dash() -> String {
    "-".to_string()
}

fn seeds_pm(m: Option<f64>, sd: Option<f64>) -> String {
    match (m, sd) {
        (Some(m), Some(sd)) => format!("{:.1} ± {:.1}", 100.0 * m, 100.0 * sd),
        (m, _) => pct(m),
    }
}

/// The per-task RR of `phase` with its Katz 95% interval (the same counts `compare` used).
pub fn rr_ci(r: &CompareRow, phase: Phase) -> Option<(f64, bool, f64, (f64, f64))> {
    let (fe, ne) = phase_counts(&r.exposed.counts, phase);
    let (fr, nr) = phase_counts(&r.reference.counts, phase);
    let (rr, var) = risk_ratio(fe, ne, fr, nr)?;
    Some((rr.rr, rr.corrected, var, log_normal_95(rr.rr, var)))
}

/// A value with its 95% interval.
type WithCi = (f64, (f64, f64));

/// Eq. 6 over the comparison's tail tasks with its 95% interval, and the tasks it covers.
pub fn gm_ci(c: &Comparison, phase: Phase) -> (Option<WithCi>, usize) {
    let v: Vec<(f64, f64)> =
        c.rows.iter().filter(|r| r.group == Group::Tail).filter_map(|r| rr_ci(r, phase)).map(|x| (x.0, x.2)).collect();
    (geometric_mean_95(&v), v.len())
}

fn pct_ci(x: Option<(f64, (f64, f64))>) -> String {
    x.map(|(v, (lo, hi))| format!("{:.1} ({:.1}–{:.1})", 100.0 * v, 100.0 * lo, 100.0 * hi))
        .unwrap_or_else(|| "-".into())
}

/// The paper's per-task RR from its rounded Table 3 (p_exec converted to Eq. 4).
fn paper_rr(index: Option<usize>, phase: Phase) -> Option<f64> {
    let (l, f) = (TABLE3_LT.get(index? - 1)?, TABLE3_FULL.get(index? - 1)?);
    let p = |c: &Table3Cell| match phase {
        Phase::Approach => c.p_appr,
        Phase::Execution => Some(c.p_exec_share? / (1.0 - c.p_appr?)),
    };
    Some(p(l)? / p(f)?)
}

pub fn table3(runs: &Runs) -> Section {
    let full = runs.get("full").map(|r| &r.summary);
    let lt = runs.get("lt").map(|r| &r.summary);
    let sides = [("FULL", &TABLE3_FULL, full), ("LT", &TABLE3_LT, lt)];
    let mut o = runs.missing(&["full", "lt"]).unwrap_or_default();
    let mut head = vec!["group".to_string(), "task".to_string()];
    for (n, _, s) in &sides {
        let cols: &[&str] = if s.is_some() {
            &["p_appr", "paper", "p_exec (Eq. 4)", "n_exec/N", "paper", "success % ± seeds", "paper"]
        } else {
            &["p_appr paper", "n_exec/N paper", "success % paper"]
        };
        head.extend(cols.iter().map(|c| format!("{n} {c}")));
    }
    o += &format!("| {} |\n|{}\n", head.join(" | "), "---|".repeat(head.len()));
    for r in rows(&[full, lt]) {
        let mut cells = vec![r.group.as_str().to_string(), r.label.clone()];
        for (_, p, s) in &sides {
            let pc = r.index.and_then(|i| p.get(i - 1));
            let pp = pc.map(|c| (prob(c.p_appr), prob(c.p_exec_share), format!("{:.1} ± {:.2}", c.success_pct, c.pm)));
            let (pa, pe, ps) = pp.unwrap_or_else(|| (dash(), dash(), dash()));
            match s {
                Some(s) => {
                    let t = task(s, &r);
                    let f = |g: &dyn Fn(&TaskSummary) -> Option<f64>| t.and_then(g);
                    let ours_s =
                        t.map(|t| seeds_pm(t.success_rate, t.seed_std)).unwrap_or_else(|| "not evaluated".into());
                    cells.extend([
                        prob(f(&|t| t.p_appr)),
                        pa,
                        prob(f(&|t| t.p_exec)),
                        prob(f(&|t| t.p_exec_share)),
                        pe,
                        ours_s,
                        ps,
                    ]);
                }
                None => cells.extend([pa, pe, ps]),
            }
        }
        o += &format!("| {} |\n", cells.join(" | "));
    }
    for (g, name, range) in [("head", "head", paper::HEAD), ("tail", "tail", paper::TAIL), ("overall", "all", 0..10)] {
        let mut cells = vec![format!("**{name}**"), "mean".to_string()];
        for (_, p, s) in &sides {
            let paper_s = format!("{:.1}", paper::table3_mean(p, range.clone()));
            match s.and_then(|s| s.groups.iter().find(|x| x.group == g)) {
                Some(x) => cells.extend([
                    prob(x.p_appr),
                    dash(),
                    prob(x.p_exec),
                    prob(x.p_exec_share),
                    dash(),
                    seeds_pm(x.success_rate, x.seed_std),
                    paper_s,
                ]),
                None if s.is_some() => cells.extend([dash(), dash(), dash(), dash(), dash(), dash(), paper_s]),
                None => cells.extend([dash(), dash(), paper_s]),
            }
        }
        o += &format!("| {} |\n", cells.join(" | "));
    }
    o += "\nOurs: p_appr = n_appr / N (Eq. 3); p_exec (Eq. 4) = n_exec / (n_exec + n_succ), which the relative risk uses; n_exec / N is the quantity the paper's p_exec column prints (there p_appr + p_exec = 1 − success in every row). Success ± is the sample std over seeds in percentage points; the paper's ± is printed as in its table (its unit is not stated). Group rows are `vla eval`'s means over tasks. Head = T1–T3 for every run, as in the paper.\n";
    if let (Some(f), Some(l)) = (full, lt) {
        o += &rr_table(&compare(
            l,
            f,
            &runs.get("lt").map(|r| r.path.display().to_string()).unwrap_or_default(),
            &runs.get("full").map(|r| r.path.display().to_string()).unwrap_or_default(),
        ));
    }
    Section {
        name: "table3",
        title: "Table 3: phase-wise failure, LIBERO-Core-FULL vs LIBERO-Core-LT",
        body: o,
        chart: None,
    }
}

fn rr_table(c: &Comparison) -> String {
    let mut o =
        String::from("\n## Relative risk per phase, LT (exposed) vs FULL (reference), tail tasks (Eq. 5-6)\n\n");
    o += "| task | RR_appr % (95% CI) | paper | RR_exec % (95% CI) | paper (Eq. 4) |\n|---|---|---|---|---|\n";
    let cell = |x: Option<(f64, bool, f64, (f64, f64))>| match x {
        Some((rr, corr, _, (lo, hi))) => {
            format!("{:.1}{} ({:.1}–{:.1})", 100.0 * rr, if corr { "*" } else { "" }, 100.0 * lo, 100.0 * hi)
        }
        None => "-".into(),
    };
    let pcell = |x: Option<f64>| x.map(|v| format!("{:.1}", 100.0 * v)).unwrap_or_else(|| "-".into());
    for r in c.rows.iter().filter(|r| r.group == Group::Tail) {
        let index = r.label.strip_prefix('T').and_then(|i| i.parse().ok());
        o += &format!(
            "| {} | {} | {} | {} | {} |\n",
            r.label,
            cell(rr_ci(r, Phase::Approach)),
            pcell(paper_rr(index, Phase::Approach)),
            cell(rr_ci(r, Phase::Execution)),
            pcell(paper_rr(index, Phase::Execution))
        );
    }
    let (ga, na) = gm_ci(c, Phase::Approach);
    let (ge, ne) = gm_ci(c, Phase::Execution);
    o += &format!(
        "| **geometric mean** (ours over {na} / {ne} of {} tail tasks) | **{}** | **{:.2}** | **{}** | **{:.2}** |\n",
        c.tail_tasks,
        pct_ci(ga),
        paper::RR_APPR_PCT,
        pct_ci(ge),
        paper::RR_EXEC_PCT
    );
    o += "\nThe paper's per-task RRs are recomputed from its rounded Table 3 (p_exec converted to Eq. 4 as n_exec/N ÷ (1 − p_appr)); its geometric means are the text's (§III-D). `*`: a zero count, Haldane–Anscombe corrected as in `vla compare`. Intervals: Katz's log method per task; for the geometric mean, Var(ln GM) = Σ Var(ln RRᵢ) / k², tasks taken as independent.\n";
    o += "\n### The `vla compare` table\n\n";
    o += &c.to_markdown();
    o
}
