//! How the paper's phase split moves with the approach threshold (issue 16 item 3). The paper
//! (§III-D) defines the approach phase as reaching "the immediate vicinity of the primary object"
//! without a number, and its central finding (tail tasks fail mostly in the approach phase) rests
//! on where that line is drawn. Every episode record keeps the gripper's closest distance to the
//! object's collision box while the object stood still and the step it first moved
//! (`approach_closest_m`, `object_moved_step`), which decide the outcome under any margin
//! (`data::analysis::phases::reached_with_margin`); this module recounts n_appr / n_exec / n_succ
//! per task at the margins of `SENSITIVITY_MARGINS` and reports p_appr / p_exec (Eq. 3–4) per
//! group, as means over tasks like the main table. Pure functions over the records.
use super::plan::{EpisodeKey, Plan};
use super::record::EpisodeRecord;
use super::rollout::classify;
use super::summary::{mean, prob};
use data::analysis::phases::{reached_with_margin, SENSITIVITY_MARGINS};
use data::analysis::stats::PhaseCounts;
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

/// Every margin × group, or nothing when no record carries the distance (records written before
/// it existed). `groups[ti]` is task `ti`'s group name.
pub fn sensitivity(plan: &Plan, records: &BTreeMap<EpisodeKey, EpisodeRecord>, groups: &[&str]) -> Vec<MarginSplit> {
    let mut out = Vec::new();
    for margin in SENSITIVITY_MARGINS {
        let per_task = counts_at(plan, records, margin);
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
        let rows = sensitivity(&plan, &recs, &["head", "tail"]);
        assert_eq!(rows.len(), 9);
        let head5 = rows.iter().find(|r| r.group == "head" && r.margin == 0.05).unwrap();
        assert_eq!(head5.p_appr, Some(0.5));
        assert_eq!(head5.p_exec, Some(1.0));
        let md = to_markdown(&rows, "box + 5 cm");
        assert!(md.contains("| 10 cm | head | 0.250 | 1.000 | 0 |"), "{md}");
    }

    #[test]
    fn nothing_without_distances() {
        let tasks = data::task_set::parse_task_set("core:1").unwrap();
        let plan = Plan::new(tasks, vec![0], 2, StepLimit::Fixed(300)).unwrap();
        let recs: BTreeMap<_, _> = plan.jobs.iter().map(|j| (plan.key(j), record(&plan, j, false, None))).collect();
        assert!(sensitivity(&plan, &recs, &["head"]).is_empty());
        assert_eq!(to_markdown(&[], "x"), "");
    }
}
