//! How the paper's phase split moves with the approach threshold. The paper
//! (§III-D) defines the approach phase as reaching "the immediate vicinity of the primary object"
//! without a number, and its central finding (tail tasks fail mostly in the approach phase) rests
//! on where that line is drawn. Every episode record keeps the gripper's closest distance to the
//! object's collision box while the object stood still and the step it first moved
//! (`approach_closest_m`, `object_moved_step`), which decide the outcome under any margin
//! (`data::analysis::phases::reached_with_margin`); this module recounts n_appr / n_exec / n_succ
//! per task at the margins of `SENSITIVITY_MARGINS` and reports p_appr / p_exec (Eq. 3–4) per
//! group, as means over tasks like the main table; each task's counts per margin travel in
//! `eval.json` (`counts_by_margin`), so `vla compare` can recompute Eq. 6 at every margin
//! ([`margin_rr`]). Pure functions over the records.
use super::plan::{EpisodeKey, Plan};
use super::record::EpisodeRecord;
use super::rollout::classify;
use super::summary::{mean, pct, prob};
use data::analysis::phases::{reached_with_margin, SENSITIVITY_MARGINS};
use data::analysis::stats::{geometric_mean, relative_risk, Phase, PhaseCounts};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// The phase split of one group at one margin.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MarginSplit {
    /// Metres.
    pub margin: f64,
    /// `head`, `tail` or `overall`.
    pub group: String,
    /// Mean over the group's tasks.
    pub p_appr: Option<f64>,
    pub p_exec: Option<f64>,
    /// Successful episodes this margin would call approach failures (the rule would be wrong).
    pub success_without_approach: usize,
}

/// Per task (in plan order) the phase counts at `margin`, over the finished episodes that carry
/// the distance; `None` for a task with none.
pub fn counts_at(
    plan: &Plan,
    records: &BTreeMap<EpisodeKey, EpisodeRecord>,
    margin: f64,
) -> Vec<(Option<PhaseCounts>, usize)> {
    (0..plan.tasks.len())
        .map(|ti| {
            let (mut c, mut missed, mut any) = (PhaseCounts::default(), 0, false);
            for j in plan.jobs.iter().filter(|j| j.task == ti) {
                let Some(r) = records.get(&plan.key(j)) else { continue };
                let (Some(_), None, Some(closest)) = (r.outcome, &r.error, r.approach_closest_m) else { continue };
                let reached = reached_with_margin(closest, r.object_moved_step, margin);
                c.add(classify(r.success, reached));
                missed += usize::from(r.success && !reached);
                any = true;
            }
            (any.then_some(c), missed)
        })
        .collect()
}

/// One task's phase counts at one margin (`TaskSummary::counts_by_margin`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MarginCounts {
    /// Metres.
    pub margin: f64,
    pub counts: PhaseCounts,
}

/// [`counts_at`] at every margin of `SENSITIVITY_MARGINS`: counted once per report, read by
/// [`per_task`] and [`sensitivity`].
pub type ByMargin = Vec<(f64, Vec<(Option<PhaseCounts>, usize)>)>;

pub fn by_margin(plan: &Plan, records: &BTreeMap<EpisodeKey, EpisodeRecord>) -> ByMargin {
    SENSITIVITY_MARGINS.iter().map(|&m| (m, counts_at(plan, records, m))).collect()
}

/// Per task (in plan order) its counts at every margin; empty for a task none of whose records
/// carries the distance.
pub fn per_task(by: &ByMargin) -> Vec<Vec<MarginCounts>> {
    let mut out = vec![Vec::new(); by.first().map_or(0, |(_, tasks)| tasks.len())];
    for (margin, tasks) in by {
        for (ti, (c, _)) in tasks.iter().enumerate() {
            if let Some(counts) = *c {
                out[ti].push(MarginCounts { margin: *margin, counts });
            }
        }
    }
    out
}

/// Eq. 6 of two evaluations at one approach margin.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MarginRr {
    /// Metres.
    pub margin: f64,
    /// Geometric means over the tail tasks where the task's RR is defined.
    pub rr_appr: Option<f64>,
    pub rr_exec: Option<f64>,
    pub rr_appr_tasks: usize,
    pub rr_exec_tasks: usize,
}

/// Eq. 5 per task and Eq. 6 over them at every margin both sides recorded; `tail` holds, per tail
/// task, the exposed and the reference evaluation's `counts_by_margin`. Empty when no task has
/// counts on both sides (evaluations recorded before the distance existed).
pub fn margin_rr(tail: &[(&[MarginCounts], &[MarginCounts])]) -> Vec<MarginRr> {
    let at = |v: &[MarginCounts], m: f64| v.iter().find(|c| (c.margin - m).abs() < 1e-9).map(|c| c.counts);
    let mut out = Vec::new();
    for margin in SENSITIVITY_MARGINS {
        let pairs: Vec<(PhaseCounts, PhaseCounts)> =
            tail.iter().filter_map(|(e, r)| Some((at(e, margin)?, at(r, margin)?))).collect();
        if pairs.is_empty() {
            continue;
        }
        let gm = |phase: Phase| {
            let v: Vec<f64> = pairs.iter().filter_map(|(e, r)| relative_risk(e, r, phase)).map(|r| r.rr).collect();
            (geometric_mean(&v), v.len())
        };
        let ((rr_appr, rr_appr_tasks), (rr_exec, rr_exec_tasks)) = (gm(Phase::Approach), gm(Phase::Execution));
        out.push(MarginRr { margin, rr_appr, rr_exec, rr_appr_tasks, rr_exec_tasks });
    }
    out
}

/// The markdown table `compare.md` appends (empty without data).
pub fn margin_rr_markdown(rows: &[MarginRr], rule: &str) -> String {
    if rows.is_empty() {
        return String::new();
    }
    let mut o = format!(
        "\nEq. 6 by approach margin (the reports' rule: {rule}; the paper gives no threshold, and its \
         central finding rests on where the approach phase ends):\n\n\
         | margin | RR_appr % | RR_exec % | tail tasks (appr / exec) |\n|---|---|---|---|\n"
    );
    for r in rows {
        o += &format!(
            "| {:.0} cm | {} | {} | {} / {} |\n",
            r.margin * 100.0,
            pct(r.rr_appr),
            pct(r.rr_exec),
            r.rr_appr_tasks,
            r.rr_exec_tasks
        );
    }
    o
}

/// Every margin × group, or nothing when no record carries the distance (records written before
/// it existed). `groups[ti]` is task `ti`'s group name.
pub fn sensitivity(by: &ByMargin, groups: &[&str]) -> Vec<MarginSplit> {
    let mut out = Vec::new();
    for &(margin, ref per_task) in by {
        if per_task.iter().all(|(c, _)| c.is_none()) {
            return Vec::new();
        }
        for g in ["head", "tail", "overall"] {
            let members: Vec<&(Option<PhaseCounts>, usize)> =
                per_task.iter().zip(groups).filter(|(_, tg)| g == "overall" || **tg == g).map(|(c, _)| c).collect();
            if members.is_empty() {
                continue;
            }
            let group_mean = |f: &dyn Fn(&PhaseCounts) -> Option<f64>| {
                mean(&members.iter().filter_map(|(c, _)| c.as_ref().and_then(f)).collect::<Vec<_>>())
            };
            out.push(MarginSplit {
                margin,
                group: g.to_string(),
                p_appr: group_mean(&|c| c.p_appr()),
                p_exec: group_mean(&|c| c.p_exec()),
                success_without_approach: members.iter().map(|(_, m)| m).sum(),
            });
        }
    }
    out
}

/// The markdown table `eval.md` appends (empty without data).
pub fn to_markdown(rows: &[MarginSplit], rule: &str) -> String {
    if rows.is_empty() {
        return String::new();
    }
    let mut o = format!(
        "\napproach-phase split by margin (this report's rule: {rule}; the paper gives no threshold):\n\n\
         | margin | group | p_appr | p_exec (Eq. 4) | successes the margin misses |\n|---|---|---|---|---|\n"
    );
    for r in rows {
        o += &format!(
            "| {:.0} cm | {} | {} | {} | {} |\n",
            r.margin * 100.0,
            r.group,
            prob(r.p_appr),
            prob(r.p_exec),
            r.success_without_approach
        );
    }
    o
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::plan::{Plan, StepLimit};
    use crate::eval::record::test_record;

    fn record(plan: &Plan, j: &crate::eval::plan::Job, success: bool, closest: Option<f64>) -> EpisodeRecord {
        let mut r = test_record(plan, j, Some(classify(success, closest.is_some_and(|d| d <= 0.05))));
        r.approach_closest_m = closest;
        r
    }

    #[test]
    fn the_split_moves_with_the_margin() {
        let tasks = data::task_set::parse_task_set("core:1,4").unwrap();
        let plan = Plan::new(tasks, vec![0], 4, StepLimit::Fixed(300)).unwrap();
        // Task 0: closest 0, 0.04, 0.08, 0.2 m, all failures; task 1: one success at 0.02 m, rest old records.
        let mut recs = BTreeMap::new();
        for j in &plan.jobs {
            let (success, closest) = match (j.task, j.episode) {
                (0, e) => (false, Some([0.0, 0.04, 0.08, 0.2][e])),
                (_, 0) => (true, Some(0.02)),
                _ => (false, None),
            };
            recs.insert(plan.key(j), record(&plan, j, success, closest));
        }
        let c3 = counts_at(&plan, &recs, 0.03);
        assert_eq!(c3[0].0, Some(PhaseCounts { n_appr: 3, n_exec: 1, n_succ: 0 }));
        assert_eq!(c3[1].0, Some(PhaseCounts { n_appr: 0, n_exec: 0, n_succ: 1 }), "old records are left out");
        let c10 = counts_at(&plan, &recs, 0.10);
        assert_eq!(c10[0].0, Some(PhaseCounts { n_appr: 1, n_exec: 3, n_succ: 0 }));
        let rows = sensitivity(&by_margin(&plan, &recs), &["head", "tail"]);
        assert_eq!(rows.len(), 9);
        let head5 = rows.iter().find(|r| r.group == "head" && r.margin == 0.05).unwrap();
        assert_eq!(head5.p_appr, Some(0.5));
        assert_eq!(head5.p_exec, Some(1.0));
        let md = to_markdown(&rows, "box + 5 cm");
        assert!(md.contains("| 10 cm | head | 0.250 | 1.000 | 0 |"), "{md}");
    }

    #[test]
    fn eq6_is_recomputed_at_every_margin() {
        let c = |n_appr, n_exec, n_succ| PhaseCounts { n_appr, n_exec, n_succ };
        let mc = |m: f64, counts| MarginCounts { margin: m, counts };
        // One tail task; at 3 cm the exposed policy fails the approach 4/10 vs 2/10 (RR 2), at
        // 10 cm 1/10 vs 1/10 (RR 1); the execution RR moves the other way. 5 cm is missing on
        // the reference side (an older evaluation), so that margin is left out.
        let exposed = [mc(0.03, c(4, 4, 2)), mc(0.05, c(3, 5, 2)), mc(0.10, c(1, 7, 2))];
        let reference = [mc(0.03, c(2, 2, 6)), mc(0.10, c(1, 3, 6))];
        let rows = margin_rr(&[(&exposed, &reference)]);
        assert_eq!(rows.len(), 2);
        assert!((rows[0].rr_appr.unwrap() - 2.0).abs() < 1e-12);
        assert!((rows[0].rr_exec.unwrap() - (4.0 / 6.0) / (2.0 / 8.0)).abs() < 1e-12);
        assert!((rows[1].margin - 0.10).abs() < 1e-12 && (rows[1].rr_appr.unwrap() - 1.0).abs() < 1e-12);
        assert!((rows[1].rr_exec.unwrap() - (7.0 / 9.0) / (3.0 / 9.0)).abs() < 1e-12);
        assert_eq!((rows[1].rr_appr_tasks, rows[1].rr_exec_tasks), (1, 1));
        let md = margin_rr_markdown(&rows, "box + 5 cm");
        assert!(md.contains("| 3 cm | 200.0 | 266.7 | 1 / 1 |"), "{md}");
        assert!(margin_rr(&[(&exposed, &[])]).is_empty() && margin_rr_markdown(&[], "x").is_empty());
    }

    #[test]
    fn per_task_counts_travel_with_the_summary() {
        let tasks = data::task_set::parse_task_set("core:1,4").unwrap();
        let plan = Plan::new(tasks, vec![0], 2, StepLimit::Fixed(300)).unwrap();
        let recs: BTreeMap<_, _> = plan
            .jobs
            .iter()
            .map(|j| (plan.key(j), record(&plan, j, false, (j.task == 0).then_some([0.02, 0.08][j.episode]))))
            .collect();
        let v = per_task(&by_margin(&plan, &recs));
        assert_eq!(v[0].len(), 3);
        assert_eq!(v[0][0].counts, PhaseCounts { n_appr: 1, n_exec: 1, n_succ: 0 });
        assert_eq!(v[0][2].counts, PhaseCounts { n_appr: 0, n_exec: 2, n_succ: 0 });
        assert!(v[1].is_empty(), "a task without distances has no margin counts");
    }

    #[test]
    fn nothing_without_distances() {
        let tasks = data::task_set::parse_task_set("core:1").unwrap();
        let plan = Plan::new(tasks, vec![0], 2, StepLimit::Fixed(300)).unwrap();
        let recs: BTreeMap<_, _> = plan.jobs.iter().map(|j| (plan.key(j), record(&plan, j, false, None))).collect();
        assert!(sensitivity(&by_margin(&plan, &recs), &["head"]).is_empty());
        assert_eq!(to_markdown(&[], "x"), "");
    }
}
