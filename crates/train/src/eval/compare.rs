//! The paper's phase-wise comparison of two evaluations (§III-D, Table 3, Fig. 1): an exposed
//! group (e.g. a policy trained on LIBERO-Core-LT) against a reference (the same recipe on
//! LIBERO-Core-FULL). Per task: p_appr, p_exec and the success rate of both; the relative risk of
//! each phase RR = p_exposed / p_reference (Eq. 5); over the tail tasks the geometric mean of the
//! per-task RRs (Eq. 6); and the relative degradation of the success rate
//! (succ_ref − succ_exp) / succ_ref (Fig. 1).
//!
//! Zeros: a phase with no failures in either group would make Eq. 5 zero or infinite. Then that
//! task's RR uses the Haldane–Anscombe correction of `data::analysis::stats::relative_risk` (+0.5
//! failures and +0.5 non-failures in both groups) and is marked `*`. A phase a group never reached (no
//! execution trials because every rollout failed the approach) has no p at all: that task's RR
//! is undefined (`-`) and Eq. 6 is taken over the tail tasks where it is defined, with the count
//! reported. A degradation with a zero reference success rate is undefined and left out (`-`).
//! Head and tail follow the exposed evaluation's groups (its training counts). Eq. 6 is also
//! recomputed at the other approach margins both evaluations recorded (`eval::sensitivity`).
use super::sensitivity::{margin_rr, margin_rr_markdown, MarginRr};
use super::summary::{pct, prob, EvalSummary, TaskSummary};
use data::analysis::groups::Group;
use data::analysis::stats::{geometric_mean, relative_risk, Phase, PhaseCounts, RelativeRisk};
use serde::{Deserialize, Serialize};

/// One evaluation's figures for a task.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Side {
    pub counts: PhaseCounts,
    pub p_appr: Option<f64>,
    /// Eq. 4 (what the RR uses).
    pub p_exec: Option<f64>,
    /// n_exec / N, the paper's printed Table 3 column.
    #[serde(default)]
    pub p_exec_share: Option<f64>,
    pub success_rate: Option<f64>,
    pub seed_std: Option<f64>,
}

impl Side {
    fn of(t: &TaskSummary) -> Self {
        Self {
            counts: t.counts,
            p_appr: t.p_appr,
            p_exec: t.p_exec,
            p_exec_share: t.counts.p_exec_share(),
            success_rate: t.success_rate,
            seed_std: t.seed_std,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CompareRow {
    pub task: String,
    pub label: String,
    pub instruction: String,
    pub group: Group,
    pub reference: Side,
    pub exposed: Side,
    pub rr_appr: Option<RelativeRisk>,
    pub rr_exec: Option<RelativeRisk>,
    /// (succ_ref − succ_exp) / succ_ref.
    pub degradation: Option<f64>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Comparison {
    pub exposed: String,
    pub reference: String,
    pub rows: Vec<CompareRow>,
    /// Eq. 6 over the tail tasks where the task's RR is defined.
    pub rr_appr: Option<f64>,
    pub rr_exec: Option<f64>,
    pub tail_tasks: usize,
    /// Tail tasks each geometric mean is over.
    pub rr_appr_tasks: usize,
    pub rr_exec_tasks: usize,
    /// Tail tasks whose RR needed the zero correction, per phase.
    pub corrected_appr: usize,
    pub corrected_exec: usize,
    pub only_in_exposed: Vec<String>,
    pub only_in_reference: Vec<String>,
    /// Protocol settings that differ between the two evaluations (should be empty).
    pub protocol_differences: Vec<String>,
    /// Eq. 6 at each approach margin (empty for evaluations without the distances).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub by_margin: Vec<MarginRr>,
    /// The exposed evaluation's approach rule, which the main table uses.
    #[serde(default)]
    pub approach_rule: String,
}

/// The protocol settings of two evaluations that differ, as `field: a vs b`.
pub fn protocol_differences(a: &EvalSummary, b: &EvalSummary) -> Vec<String> {
    let (ma, mb) = (&a.manifest, &b.manifest);
    let mut out = Vec::new();
    let mut check = |name: &str, x: String, y: String| {
        if x != y {
            out.push(format!("{name}: {x} vs {y}"));
        }
    };
    check("step_limit", ma.step_limit.clone(), mb.step_limit.clone());
    check("render_size", ma.render_size.to_string(), mb.render_size.to_string());
    check("fast_render", ma.fast_render.to_string(), mb.fast_render.to_string());
    check("lean_render", ma.lean_render.to_string(), mb.lean_render.to_string());
    check("settle_steps", ma.settle_steps.to_string(), mb.settle_steps.to_string());
    check("approach_rule", format!("{:?}", ma.approach_rule), format!("{:?}", mb.approach_rule));
    let exec = |m: &crate::eval::record::Manifest| m.execution().map(|e| e.describe()).unwrap_or_else(|| "-".into());
    check("action_execution", exec(ma), exec(mb));
    check("seeds", format!("{:?}", a.seeds), format!("{:?}", b.seeds));
    check("episodes_per_seed", a.episodes_per_seed.to_string(), b.episodes_per_seed.to_string());
    out
}

/// Matches the tasks of two evaluations and computes Eq. 5, Eq. 6 and the degradation.
pub fn compare(exposed: &EvalSummary, reference: &EvalSummary, exposed_name: &str, reference_name: &str) -> Comparison {
    let mut rows = Vec::new();
    let mut tail_margins = Vec::new();
    let mut only_in_exposed = Vec::new();
    for e in &exposed.tasks {
        let Some(r) = reference.tasks.iter().find(|r| r.clean_id() == e.clean_id()) else {
            only_in_exposed.push(e.task.clone());
            continue;
        };
        let degradation = match (r.success_rate, e.success_rate) {
            (Some(rs), Some(es)) if rs > 0.0 => Some((rs - es) / rs),
            _ => None,
        };
        if e.group == Group::Tail {
            tail_margins.push((e.counts_by_margin.as_slice(), r.counts_by_margin.as_slice()));
        }
        rows.push(CompareRow {
            task: e.task.clone(),
            label: e.label.clone(),
            instruction: e.instruction.clone(),
            group: e.group,
            reference: Side::of(r),
            exposed: Side::of(e),
            rr_appr: relative_risk(&e.counts, &r.counts, Phase::Approach),
            rr_exec: relative_risk(&e.counts, &r.counts, Phase::Execution),
            degradation,
        });
    }
    let only_in_reference = reference
        .tasks
        .iter()
        .filter(|r| !exposed.tasks.iter().any(|e| e.clean_id() == r.clean_id()))
        .map(|r| r.task.clone())
        .collect();
    let tail: Vec<&CompareRow> = rows.iter().filter(|r| r.group == Group::Tail).collect();
    let gm = |f: &dyn Fn(&CompareRow) -> Option<RelativeRisk>| -> (Option<f64>, usize, usize) {
        let rr: Vec<RelativeRisk> = tail.iter().filter_map(|r| f(r)).collect();
        let v: Vec<f64> = rr.iter().map(|r| r.rr).collect();
        (geometric_mean(&v), v.len(), rr.iter().filter(|r| r.corrected).count())
    };
    let (rr_appr, rr_appr_tasks, corrected_appr) = gm(&|r| r.rr_appr);
    let (rr_exec, rr_exec_tasks, corrected_exec) = gm(&|r| r.rr_exec);
    Comparison {
        exposed: exposed_name.to_string(),
        reference: reference_name.to_string(),
        tail_tasks: tail.len(),
        rows,
        rr_appr,
        rr_exec,
        rr_appr_tasks,
        rr_exec_tasks,
        corrected_appr,
        corrected_exec,
        only_in_exposed,
        only_in_reference,
        protocol_differences: protocol_differences(exposed, reference),
        by_margin: margin_rr(&tail_margins),
        approach_rule: exposed.manifest.approach_rule.to_string(),
    }
}

fn rr_cell(r: Option<RelativeRisk>) -> String {
    match r {
        Some(r) => format!("{:.1}{}", 100.0 * r.rr, if r.corrected { "*" } else { "" }),
        None => "-".into(),
    }
}

impl Comparison {
    /// Table 3 with RR columns, as markdown.
    pub fn to_markdown(&self) -> String {
        let mut o = format!("exposed: `{}`; reference: `{}`\n\n", self.exposed, self.reference);
        if !self.protocol_differences.is_empty() {
            o += &format!(
                "WARNING: the two evaluations ran under different protocols: {}\n\n",
                self.protocol_differences.join("; ")
            );
        }
        o += "| group | task | ref p_appr | ref p_exec (Eq. 4) | ref n_exec/N | ref success % | exp p_appr | exp p_exec (Eq. 4) | exp n_exec/N | exp success % | RR_appr % | RR_exec % | degradation % |\n";
        o += "|---|---|---|---|---|---|---|---|---|---|---|---|---|\n";
        let sr = |s: &Side| match (s.success_rate, s.seed_std) {
            (Some(m), Some(sd)) => format!("{:.1} ± {:.1}", 100.0 * m, 100.0 * sd),
            (m, _) => pct(m),
        };
        for r in &self.rows {
            let tail = r.group == Group::Tail;
            o += &format!(
                "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
                r.group.as_str(),
                r.label,
                prob(r.reference.p_appr),
                prob(r.reference.p_exec),
                prob(r.reference.p_exec_share),
                sr(&r.reference),
                prob(r.exposed.p_appr),
                prob(r.exposed.p_exec),
                prob(r.exposed.p_exec_share),
                sr(&r.exposed),
                if tail { rr_cell(r.rr_appr) } else { "-".into() },
                if tail { rr_cell(r.rr_exec) } else { "-".into() },
                pct(r.degradation)
            );
        }
        let g = |x: Option<f64>| x.map(|v| format!("{:.2}", 100.0 * v)).unwrap_or_else(|| "-".into());
        o += &format!(
            "| **RR (Eq. 6)** | geometric mean over the tail tasks ({} of {} for RR_appr, {} of {} for RR_exec) | | | | | | | | | **{}** | **{}** | |\n",
            self.rr_appr_tasks,
            self.tail_tasks,
            self.rr_exec_tasks,
            self.tail_tasks,
            g(self.rr_appr),
            g(self.rr_exec)
        );
        o += &format!(
            "\n`*` a zero failure count in a group: Haldane–Anscombe correction, +0.5 failures and +0.5 non-failures in both groups ({} tail tasks for RR_appr, {} for RR_exec). RR `-`: a group never reached that phase (no trials), so the task is left out of Eq. 6. RR > 100% means the exposed policy fails that phase more often. Degradation = (succ_ref − succ_exp) / succ_ref; `-` where the reference never succeeded.\n",
            self.corrected_appr, self.corrected_exec
        );
        o += &margin_rr_markdown(&self.by_margin, &self.approach_rule);
        if !self.only_in_exposed.is_empty() || !self.only_in_reference.is_empty() {
            o += &format!(
                "tasks in one evaluation only (left out): {}\n",
                [self.only_in_exposed.clone(), self.only_in_reference.clone()].concat().join(", ")
            );
        }
        o
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::plan::{Plan, StepLimit};
    use crate::eval::record::{test_manifest, test_record};
    use crate::eval::summary::summarize;
    use data::analysis::groups::Grouping;
    use data::analysis::stats::Outcome;
    use std::collections::BTreeMap;

    /// An evaluation of Core tasks 1, 4, 5 with given (n_appr, n_exec, n_succ) per task.
    fn eval(counts: [(usize, usize, usize); 3]) -> EvalSummary {
        eval_of("core:1,4,5", counts)
    }

    /// An evaluation of three tasks with given (n_appr, n_exec, n_succ) per task.
    fn eval_of(set: &str, counts: [(usize, usize, usize); 3]) -> EvalSummary {
        let tasks = data::task_set::parse_task_set(set).unwrap();
        let n: usize = counts[0].0 + counts[0].1 + counts[0].2;
        let plan = Plan::new(tasks, vec![0], n, StepLimit::Fixed(350)).unwrap();
        let mut recs = BTreeMap::new();
        for j in &plan.jobs {
            let (a, e, _) = counts[j.task];
            let o = if j.episode < a {
                Outcome::ApproachFailed
            } else if j.episode < a + e {
                Outcome::ExecutionFailed
            } else {
                Outcome::Success
            };
            let mut r = test_record(&plan, j, Some(o));
            // A distance the default margin agrees with, so the margin table has rows.
            r.approach_closest_m = Some(if o == Outcome::ApproachFailed { 0.2 } else { 0.0 });
            recs.insert(r.key(), r);
        }
        let m = test_manifest("vla");
        summarize(&plan, &recs, &Grouping::libero_core_lt(), &m, &|_| None, None)
    }

    #[test]
    fn relative_risks_geometric_mean_and_degradation() {
        // Reference: task 4 fails approach 2/10, task 5 0/10 (zero → corrected).
        let reference = eval([(0, 2, 8), (2, 2, 6), (0, 5, 5)]);
        let exposed = eval([(1, 2, 7), (4, 2, 4), (6, 2, 2)]);
        let c = compare(&exposed, &reference, "lt", "full");
        assert_eq!(c.tail_tasks, 2);
        let t4 = &c.rows[1];
        assert_eq!(t4.label, "T4");
        let rr = t4.rr_appr.unwrap();
        assert!(!rr.corrected && (rr.rr - 2.0).abs() < 1e-12);
        let t5 = &c.rows[2];
        let rr5 = t5.rr_appr.unwrap();
        assert!(rr5.corrected);
        assert!((rr5.rr - (6.5 / 11.0) / (0.5 / 11.0)).abs() < 1e-9);
        assert!((c.rr_appr.unwrap() - (2.0 * rr5.rr).sqrt()).abs() < 1e-9);
        assert_eq!(c.corrected_appr, 1);
        // Degradation of task 4: (0.6 − 0.4) / 0.6.
        assert!((t4.degradation.unwrap() - 1.0 / 3.0).abs() < 1e-12);
        let md = c.to_markdown();
        assert!(md.contains("| tail | T5 |") && md.contains('*'), "{md}");
        // Every margin sees the same split here, so Eq. 6 per margin equals the main one.
        assert_eq!(c.by_margin.len(), 3);
        assert!(c.by_margin.iter().all(|m| (m.rr_appr.unwrap() - c.rr_appr.unwrap()).abs() < 1e-12));
        assert!(md.contains("Eq. 6 by approach margin") && md.contains("| 10 cm |"), "{md}");
        assert!(md.contains("| head | T1 |"), "{md}");
        let mut other = reference.clone();
        other.manifest.step_limit = "220".into();
        let c = compare(&exposed, &other, "lt", "full");
        assert_eq!(c.protocol_differences, vec!["step_limit: 350 vs 220".to_string()]);
        assert!(c.to_markdown().contains("WARNING"));
    }

    #[test]
    fn a_perturbed_evaluation_is_matched_with_the_clean_one_task_by_task() {
        let clean = eval([(0, 2, 8), (0, 0, 10), (0, 1, 9)]);
        let swap = eval_of("core:1,4,5@swap", [(3, 7, 0), (8, 2, 0), (5, 5, 0)]);
        assert_eq!(swap.tasks[1].task, "libero_object_swap/pick_up_the_ketchup_and_place_it_in_the_basket");
        assert_eq!(swap.tasks[1].clean_id(), "libero_object/pick_up_the_ketchup_and_place_it_in_the_basket");
        assert_eq!((swap.tasks[1].label.as_str(), swap.tasks[1].group), ("T4", Group::Tail), "grouped as its base");
        let c = compare(&swap, &clean, "swap", "clean");
        assert!(c.only_in_exposed.is_empty() && c.only_in_reference.is_empty(), "{c:?}");
        assert_eq!(c.rows.len(), 3);
        // T4: 8 of 10 approach failures against 0 of 10 (corrected: (8.5/11) / (0.5/11)).
        let rr = c.rows[1].rr_appr.unwrap();
        assert!(rr.corrected && (rr.rr - 17.0).abs() < 1e-9, "{rr:?}");
        assert_eq!(c.rows[1].degradation, Some(1.0));
        assert!(swap.to_markdown().contains("Perturbed tasks (libero_spatial_swap, libero_object_swap)"));
        assert!(!clean.to_markdown().contains("Perturbed tasks"));
    }

    #[test]
    fn zero_reference_success_leaves_degradation_undefined() {
        let reference = eval([(0, 0, 4), (4, 0, 0), (0, 4, 0)]);
        let exposed = eval([(0, 0, 4), (4, 0, 0), (4, 0, 0)]);
        let c = compare(&exposed, &reference, "a", "b");
        assert!(c.protocol_differences.is_empty());
        assert_eq!(c.rows[1].degradation, None);
        // Task 4: no execution trials in either group, task 5 none in the exposed one: no RR,
        // and Eq. 6 over no task is undefined.
        assert!(c.rows[1].rr_exec.is_none() && c.rows[2].rr_exec.is_none());
        assert_eq!((c.rr_exec, c.rr_exec_tasks), (None, 0));
        assert_eq!(c.rr_appr_tasks, 2);
        assert!(c.rr_appr.is_some());
    }
}
