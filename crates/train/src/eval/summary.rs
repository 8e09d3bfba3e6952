//! The evaluation report (`eval.json`, `eval.md`, stdout): per task the success rate with a
//! Wilson 95% interval, the per-seed success rates and their mean ± sample std (the paper's ±,
//! in percentage points here), the phase counts n_appr / n_exec / n_succ and p_appr / p_exec
//! (paper Eq. 3-4); per group (head, tail, overall) the mean over tasks of the same figures,
//! with a ± over seeds of the per-seed group means. Results are never silently partial: the
//! report counts planned, ran (finished, with an outcome), failed (an error stopped the episode)
//! and missing (no record at all) episodes.
use super::plan::{EpisodeKey, Plan};
use super::record::{EpisodeRecord, Manifest};
use super::runner::RunReport;
use super::sensitivity::{self, MarginCounts, MarginSplit};
use data::analysis::groups::{Group, Grouping};
use data::analysis::stats::{mean_std, wilson_95, PhaseCounts};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

pub use super::summary_markdown::{pct, prob};

/// Format version of `eval.json`.
pub const SUMMARY_VERSION: u32 = 1;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SeedRate {
    pub seed: u64,
    pub episodes: usize,
    pub success_rate: Option<f64>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TaskSummary {
    /// `suite/name`.
    pub task: String,
    /// A perturbed task's base (`libero_goal/put_the_wine_bottle_on_the_rack` for
    /// `libero_goal_swap/...`): its group, training demos and the clean row `vla compare` matches.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub base: Option<String>,
    /// Paper Table 1 index for LIBERO-Core tasks.
    pub index: Option<usize>,
    /// `T4` for Core task 4, else the task name.
    pub label: String,
    pub instruction: String,
    pub group: Group,
    pub train_demos: Option<usize>,
    pub planned: usize,
    pub ran: usize,
    pub failed: usize,
    pub missing: usize,
    pub counts: PhaseCounts,
    pub success_rate: Option<f64>,
    pub ci95: Option<[f64; 2]>,
    pub p_appr: Option<f64>,
    /// Eq. 4: n_exec / (n_exec + n_succ).
    pub p_exec: Option<f64>,
    /// n_exec / N, the column the paper's Table 3 prints as p_exec.
    #[serde(default)]
    pub p_exec_share: Option<f64>,
    pub per_seed: Vec<SeedRate>,
    pub seed_mean: Option<f64>,
    pub seed_std: Option<f64>,
    pub mean_steps: Option<f64>,
    pub mean_approach_step: Option<f64>,
    /// Successes the approach rule did not see (should be 0: the rule would be wrong).
    pub success_without_approach: usize,
    /// Scripted experts: episodes whose approach step came after the grasp began.
    pub approach_after_grasp: usize,
    /// The phase counts at other approach margins (`eval::sensitivity`), for `vla compare`;
    /// empty for records written before the distance was recorded.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub counts_by_margin: Vec<MarginCounts>,
}

impl TaskSummary {
    /// The id of the clean task this row is about: the base of a perturbed task, else its own.
    pub fn clean_id(&self) -> &str {
        self.base.as_deref().unwrap_or(&self.task)
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GroupSummary {
    /// `head`, `tail` or `overall`.
    pub group: String,
    pub tasks: usize,
    /// Mean over the group's tasks.
    pub success_rate: Option<f64>,
    /// Std over seeds of the per-seed mean success rate of the group.
    pub seed_std: Option<f64>,
    pub p_appr: Option<f64>,
    pub p_exec: Option<f64>,
    #[serde(default)]
    pub p_exec_share: Option<f64>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct Timing {
    /// Policy time per step over every finished episode of the plan.
    pub policy_ms_per_step: Option<f64>,
    /// Policy time per forward pass (episodes that count queries: the VLA's), which a chunk
    /// spreads over H steps.
    #[serde(default)]
    pub policy_ms_per_query: Option<f64>,
    /// `step` + object-pose query per step, as one worker sees it.
    pub env_ms_per_step: Option<f64>,
    /// This run: policy steps per second over all workers together.
    pub steps_per_s: Option<f64>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalSummary {
    pub version: u32,
    pub manifest: Manifest,
    pub seeds: Vec<u64>,
    pub episodes_per_seed: usize,
    pub init_states: String,
    pub grouping: String,
    pub planned: usize,
    pub ran: usize,
    pub failed: usize,
    pub missing: usize,
    pub tasks: Vec<TaskSummary>,
    pub groups: Vec<GroupSummary>,
    pub timing: Timing,
    /// What the last `vla eval` invocation itself ran.
    pub last_run: Option<RunReport>,
    /// p_appr / p_exec per group at other approach margins (`eval::sensitivity`); empty for
    /// records written before the distance was recorded.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub approach_sensitivity: Vec<MarginSplit>,
}

/// Mean of `xs`; `None` when empty.
pub(super) fn mean(xs: &[f64]) -> Option<f64> {
    (!xs.is_empty()).then(|| xs.iter().sum::<f64>() / xs.len() as f64)
}

/// Policy and environment time over the finished episodes, for [`Timing`].
#[derive(Default)]
struct TimeTotals {
    policy_s: f64,
    env_s: f64,
    steps: usize,
    /// Policy time and forward passes of the episodes that count their queries.
    query_policy_s: f64,
    queries: usize,
}

impl TimeTotals {
    fn add(&mut self, r: &EpisodeRecord) {
        self.policy_s += r.policy_s;
        self.env_s += r.env_s;
        self.steps += r.steps;
        if let Some(q) = r.queries {
            self.query_policy_s += r.policy_s;
            self.queries += q;
        }
    }

    fn timing(&self, run: Option<&RunReport>) -> Timing {
        let (steps, queries) = (self.steps, self.queries);
        Timing {
            policy_ms_per_step: (steps > 0).then(|| 1e3 * self.policy_s / steps as f64),
            policy_ms_per_query: (queries > 0).then(|| 1e3 * self.query_policy_s / queries as f64),
            env_ms_per_step: (steps > 0).then(|| 1e3 * self.env_s / steps as f64),
            steps_per_s: run.filter(|r| r.wall_s > 0.0 && r.steps > 0).map(|r| r.steps as f64 / r.wall_s),
        }
    }
}

/// The row of task `t` before any episode is counted.
fn empty_task(t: &data::tasks::Task, grouping: &Grouping, prompts: &dyn Fn(&str) -> Option<String>) -> TaskSummary {
    let id = t.id();
    let index = data::tasks::core_entry(t).map(|c| c.index);
    let base = t.base_id();
    TaskSummary {
        label: index.map(|i| format!("T{i}")).unwrap_or_else(|| t.name.to_string()),
        instruction: prompts(&id).unwrap_or_else(|| t.instruction.to_string()),
        group: grouping.group(&base),
        train_demos: grouping.count(&base),
        base: t.perturbation.is_some().then_some(base),
        task: id,
        index,
        planned: 0,
        ran: 0,
        failed: 0,
        missing: 0,
        counts: PhaseCounts::default(),
        success_rate: None,
        ci95: None,
        p_appr: None,
        p_exec: None,
        p_exec_share: None,
        per_seed: Vec::new(),
        seed_mean: None,
        seed_std: None,
        mean_steps: None,
        mean_approach_step: None,
        success_without_approach: 0,
        approach_after_grasp: 0,
        counts_by_margin: Vec::new(),
    }
}

/// Counts the planned episodes of task `ti` into `s`, seed by seed (planned, missing, failed,
/// phase outcomes, the per-seed rates) and their time into `time`; returns the step counts and
/// the approach steps of the finished episodes.
fn tally_task(
    plan: &Plan,
    ti: usize,
    records: &BTreeMap<EpisodeKey, EpisodeRecord>,
    s: &mut TaskSummary,
    time: &mut TimeTotals,
) -> (Vec<f64>, Vec<f64>) {
    let (mut st, mut ap) = (Vec::new(), Vec::new());
    for &seed in &plan.seeds {
        let mut c = PhaseCounts::default();
        for j in plan.jobs.iter().filter(|j| j.task == ti && j.seed == seed) {
            s.planned += 1;
            match records.get(&plan.key(j)) {
                None => s.missing += 1,
                Some(r) => match (r.outcome, &r.error) {
                    (Some(o), None) => {
                        c.add(o);
                        s.counts.add(o);
                        s.ran += 1;
                        st.push(r.steps as f64);
                        if let Some(a) = r.approach_step {
                            ap.push(a as f64);
                        }
                        s.success_without_approach += usize::from(r.success && !r.approach_reached);
                        s.approach_after_grasp +=
                            usize::from(matches!((r.approach_step, r.grasp_step), (Some(a), Some(g)) if a > g));
                        time.add(r);
                    }
                    _ => s.failed += 1,
                },
            }
        }
        s.per_seed.push(SeedRate { seed, episodes: c.total(), success_rate: c.success_rate() });
    }
    (st, ap)
}

/// The task's rates from its counts: success with its Wilson interval, p_appr / p_exec, the
/// mean ± std over seeds, mean steps and approach step.
fn finish_rates(s: &mut TaskSummary, steps: &[f64], approach_steps: &[f64]) {
    s.success_rate = s.counts.success_rate();
    s.ci95 = (s.ran > 0).then(|| {
        let (lo, hi) = wilson_95(s.counts.n_succ, s.ran);
        [lo, hi]
    });
    s.p_appr = s.counts.p_appr();
    s.p_exec = s.counts.p_exec();
    s.p_exec_share = s.counts.p_exec_share();
    let rates: Vec<f64> = s.per_seed.iter().filter_map(|r| r.success_rate).collect();
    if !rates.is_empty() {
        let (m, sd) = mean_std(&rates);
        s.seed_mean = Some(m);
        s.seed_std = Some(sd);
    }
    s.mean_steps = mean(steps);
    s.mean_approach_step = mean(approach_steps);
}

/// Group `g` (`head`, `tail` or `overall`): the mean over its tasks of each figure, and the std
/// over seeds of the per-seed means over its tasks.
fn group_summary(plan: &Plan, tasks: &[TaskSummary], g: &str) -> GroupSummary {
    let members: Vec<&TaskSummary> = tasks.iter().filter(|t| g == "overall" || t.group.as_str() == g).collect();
    let pick = |f: &dyn Fn(&TaskSummary) -> Option<f64>| mean(&members.iter().filter_map(|t| f(t)).collect::<Vec<_>>());
    let per_seed: Vec<f64> = plan
        .seeds
        .iter()
        .filter_map(|seed| {
            mean(
                &members
                    .iter()
                    .filter_map(|t| t.per_seed.iter().find(|r| r.seed == *seed).and_then(|r| r.success_rate))
                    .collect::<Vec<_>>(),
            )
        })
        .collect();
    GroupSummary {
        group: g.to_string(),
        tasks: members.len(),
        success_rate: pick(&|t| t.success_rate),
        seed_std: (!per_seed.is_empty()).then(|| mean_std(&per_seed).1),
        p_appr: pick(&|t| t.p_appr),
        p_exec: pick(&|t| t.p_exec),
        p_exec_share: pick(&|t| t.p_exec_share),
    }
}

/// Builds the report of `plan` from the recorded episodes.
pub fn summarize(
    plan: &Plan,
    records: &BTreeMap<EpisodeKey, EpisodeRecord>,
    grouping: &Grouping,
    manifest: &Manifest,
    prompts: &dyn Fn(&str) -> Option<String>,
    run: Option<RunReport>,
) -> EvalSummary {
    let mut time = TimeTotals::default();
    let mut tasks: Vec<TaskSummary> = plan
        .tasks
        .iter()
        .enumerate()
        .map(|(ti, t)| {
            let mut s = empty_task(t, grouping, prompts);
            let (steps, approach_steps) = tally_task(plan, ti, records, &mut s, &mut time);
            finish_rates(&mut s, &steps, &approach_steps);
            s
        })
        .collect();
    let by_margin = sensitivity::by_margin(plan, records);
    for (t, m) in tasks.iter_mut().zip(sensitivity::per_task(&by_margin)) {
        t.counts_by_margin = m;
    }
    let groups = ["head", "tail", "overall"].into_iter().map(|g| group_summary(plan, &tasks, g)).collect();
    let task_groups: Vec<&str> = tasks.iter().map(|t| t.group.as_str()).collect();
    let approach_sensitivity = sensitivity::sensitivity(&by_margin, &task_groups);
    let timing = time.timing(run.as_ref());
    EvalSummary {
        version: SUMMARY_VERSION,
        manifest: manifest.clone(),
        seeds: plan.seeds.clone(),
        episodes_per_seed: plan.episodes,
        init_states: plan.describe_starts(),
        grouping: grouping.source.clone(),
        planned: tasks.iter().map(|t| t.planned).sum(),
        ran: tasks.iter().map(|t| t.ran).sum(),
        failed: tasks.iter().map(|t| t.failed).sum(),
        missing: tasks.iter().map(|t| t.missing).sum(),
        tasks,
        groups,
        timing,
        last_run: run,
        approach_sensitivity,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::plan::StepLimit;
    use crate::eval::record::test_record as rec;
    use data::analysis::stats::Outcome;

    #[test]
    fn counts_rates_groups_and_missing_episodes() {
        let tasks = data::task_set::parse_task_set("core:1,4").unwrap();
        let plan = Plan::new(tasks, vec![0, 1], 4, StepLimit::Fixed(350)).unwrap();
        let mut recs = BTreeMap::new();
        for j in &plan.jobs {
            // Task 1: seed 0 all succeed, seed 1 half. Task 4: one approach failure, one
            // execution failure, one error, one missing per seed.
            let o = match (j.task, j.seed, j.episode) {
                (0, 0, _) => Some(Outcome::Success),
                (0, 1, e) => Some(if e < 2 { Outcome::Success } else { Outcome::ExecutionFailed }),
                (1, _, 0) => Some(Outcome::ApproachFailed),
                (1, _, 1) => Some(Outcome::ExecutionFailed),
                (1, _, 2) => None,
                _ => continue,
            };
            let r = rec(&plan, j, o);
            recs.insert(r.key(), r);
        }
        let m = Manifest {
            policy: "zero".into(),
            checkpoint: None,
            instructions: None,
            step_limit: "350".into(),
            render_size: 128,
            fast_render: false,
            settle_steps: 10,
            approach_rule: Default::default(),
            action_execution: None,
            starts: None,
            weights_sha256: None,
        };
        let s = summarize(&plan, &recs, &Grouping::libero_core_lt(), &m, &|_| None, None);
        assert_eq!((s.planned, s.ran, s.failed, s.missing), (16, 12, 2, 2));
        let t1 = &s.tasks[0];
        assert_eq!(t1.counts, PhaseCounts { n_appr: 0, n_exec: 2, n_succ: 6 });
        assert_eq!(t1.success_rate, Some(0.75));
        assert_eq!(t1.per_seed[0].success_rate, Some(1.0));
        assert_eq!(t1.per_seed[1].success_rate, Some(0.5));
        assert!((t1.seed_std.unwrap() - (0.125f64).sqrt()).abs() < 1e-12);
        assert_eq!(t1.group, Group::Head);
        let t4 = &s.tasks[1];
        assert_eq!((t4.ran, t4.failed, t4.missing), (4, 2, 2));
        assert_eq!(t4.p_appr, Some(0.5));
        assert_eq!(t4.p_exec, Some(1.0));
        assert_eq!(t4.group, Group::Tail);
        assert_eq!(s.groups[2].success_rate, Some((0.75 + 0.0) / 2.0));
        assert_eq!(s.timing.policy_ms_per_step, Some(10.0));
        assert_eq!(s.timing.policy_ms_per_query, Some(40.0));
        let md = s.to_markdown();
        assert!(md.contains("| T4 |") && md.contains("16 planned, 12 ran, 2 failed to run, 2 missing"), "{md}");
        // eval.json round-trips (what `vla compare` reads).
        let back: EvalSummary = serde_json::from_str(&serde_json::to_string(&s).unwrap()).unwrap();
        assert_eq!((back.planned, back.tasks.len(), back.tasks[1].counts), (16, 2, t4.counts));
    }
}
