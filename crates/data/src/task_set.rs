//! CLI parsing of task sets and demo-count presets (paper §III-B and appendix).
//!
//! Task sets: `core` (the ten LIBERO-Core tasks in Table 1 order), `pretrain` (the other
//! libero_spatial / libero_object / libero_goal tasks), `all` (both: every task with a scripted expert), a
//! suite name (`libero_spatial`, `libero_object`, `libero_goal`, `libero_10`, `libero_90`: the
//! whole suite in LIBERO's order), `core:1,4` or `core:2-5` (Core tasks by 1-based Table 1 index,
//! in the order given), or a comma-separated list of task names, each `suite/name` or a bare
//! (unique) name.
//!
//! Perturbed suites (`data::tasks::perturbed`, evaluation only): a perturbed suite's folder name
//! (`libero_goal_swap`: its linked tasks), `suite/name` with such a folder
//! (`libero_goal_swap/put_the_wine_bottle_on_the_rack`), or `SET@P`, the tasks of any set above
//! under perturbation `P`: each task's variant in `<its suite>_P` (`core@swap`: the ten Core tasks
//! in libero_spatial_swap, libero_object_swap, libero_goal_swap) or in `libero_P`
//! (`core:4,5@object_temp_x0.1`). Every task named must have that variant, with a link to it;
//! a task without one is refused with the reason.
//!
//! Counts: `all` (keep every available demo), `full` / `lt` / `lt-shuffled` (the paper's
//! per-task counts, Core tasks only), `pareto` (the truncated Pareto rule of
//! `construct::pareto_counts` over the tasks in the order given), a single number for every
//! task, or an explicit list like `5,5,3` with one entry per task.

use serde::{Deserialize, Serialize};

use crate::construct::{pareto_counts, PARETO_ALPHA, PARETO_MAX, PARETO_MIN};
use crate::error::{DataError, Result};
use crate::tasks::perturbed::{perturbation, perturbed_suite_tasks, variant_of, Perturbation, UNLINKED};
use crate::tasks::{
    all_tasks, core_by_index, core_entry, find_task, pretrain_tasks, suite_tasks, Suite, Task, CORE_TASKS,
};

/// How many demonstrations of one task to keep.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DemoCount {
    /// Keep every available demonstration.
    All,
    /// Keep exactly this many (error if fewer are available).
    Exactly(usize),
}

/// Parse a task-set string (see the module docs) into registry tasks.
pub fn parse_task_set(spec: &str) -> Result<Vec<&'static Task>> {
    let err = |reason: String| DataError::TaskSet { spec: spec.to_string(), reason };
    let s = spec.trim();
    if let Some((set, pert)) = s.rsplit_once('@') {
        let base = parse_task_set(set).map_err(|e| err(e.to_string()))?;
        let tasks = under_perturbation(&base, pert.trim()).map_err(err)?;
        return Ok(tasks);
    }
    let tasks: Vec<&'static Task> = match s {
        "" => return Err(err("empty task set".into())),
        "core" => CORE_TASKS.iter().map(|c| &c.task).collect(),
        "pretrain" => pretrain_tasks().collect(),
        "all" => all_tasks().collect(),
        _ => {
            if let Some(suite) = Suite::parse(s) {
                suite_tasks(suite)
            } else if let Some(p) = perturbation(s) {
                whole_perturbed_suite(p).map_err(err)?
            } else if let Some(list) = s.strip_prefix("core:") {
                let mut out = Vec::new();
                for index in parse_index_list(list).map_err(err)? {
                    out.push(&core_by_index(index).map_err(|e| err(e.to_string()))?.task);
                }
                out
            } else {
                let mut out = Vec::new();
                for item in s.split(',') {
                    let item = item.trim();
                    if item.is_empty() {
                        return Err(err("empty entry in the list".into()));
                    }
                    out.push(find_task(item).map_err(|e| err(e.to_string()))?);
                }
                out
            }
        }
    };
    for (i, t) in tasks.iter().enumerate() {
        if tasks[..i].iter().any(|u| u.id() == t.id()) {
            return Err(err(format!("task {} listed twice", t.id())));
        }
    }
    Ok(tasks)
}

/// Every task of a perturbed suite, refused when one of its files has no link (a suite is never
/// taken in part).
fn whole_perturbed_suite(p: &Perturbation) -> std::result::Result<Vec<&'static Task>, String> {
    let bad: Vec<String> =
        UNLINKED.iter().filter(|u| u.suite == p.suite).map(|u| format!("{}: {}", u.name, u.reason)).collect();
    if bad.is_empty() {
        return Ok(perturbed_suite_tasks(p));
    }
    let linked = perturbed_suite_tasks(p).len();
    Err(format!(
        "{} of the {} tasks of {} have no link to a task a policy trained on ({linked} do: name them as \
         '{}/<name>' or 'core@{}'): {}",
        bad.len(),
        bad.len() + linked,
        p.suite,
        p.suite,
        p.suffix(),
        bad.join("; ")
    ))
}

/// Each task's variant under perturbation `pert` (`swap`, `object_temp_x0.1`, `temp_x0.1`).
fn under_perturbation(tasks: &[&'static Task], pert: &str) -> std::result::Result<Vec<&'static Task>, String> {
    if pert.is_empty() {
        return Err("no perturbation after '@' (e.g. core@swap)".into());
    }
    let mut out = Vec::new();
    for t in tasks {
        if t.perturbation.is_some() {
            return Err(format!("{} is already a perturbed task", t.id()));
        }
        let label = core_entry(t).map(|c| format!("T{} ({})", c.index, t.id())).unwrap_or_else(|| t.id());
        let own = format!("{}_{pert}", t.suite.as_str());
        let p = perturbation(&own).or_else(|| perturbation(&format!("libero_{pert}"))).ok_or_else(|| {
            format!("no perturbed suite {own} or libero_{pert} in the installed LIBERO package, so {label} has no '{pert}' variant")
        })?;
        match variant_of(t, p)? {
            Some(v) => out.push(v),
            None => return Err(format!("{label} has no '{pert}' variant: {} varies {} tasks only", p.suite, p.base)),
        }
    }
    Ok(out)
}

/// Refuses perturbed tasks where only LIBERO's own suites make sense (demonstrations, training,
/// the experts' check): a perturbed suite's layouts and init states stay held out for evaluation.
pub fn ensure_unperturbed(tasks: &[&Task], spec: &str) -> Result<()> {
    match tasks.iter().find(|t| t.perturbation.is_some()) {
        Some(t) => Err(DataError::TaskSet {
            spec: spec.to_string(),
            reason: format!(
                "{} is a perturbed variant of {}: perturbed suites are for `vla eval` only (their layouts and init \
                 states stay held out from demonstrations and training)",
                t.id(),
                t.base_id()
            ),
        }),
        None => Ok(()),
    }
}

/// `1,4` or `2-5` or a mix (`1,3-5`) of positive integers.
fn parse_index_list(list: &str) -> std::result::Result<Vec<usize>, String> {
    let num = |t: &str| t.trim().parse::<usize>().map_err(|_| format!("'{}' is not a task index", t.trim()));
    let mut out = Vec::new();
    for item in list.split(',') {
        match item.split_once('-') {
            Some((a, b)) => {
                let (a, b) = (num(a)?, num(b)?);
                if a > b {
                    return Err(format!("range {a}-{b} is empty"));
                }
                out.extend(a..=b);
            }
            None => out.push(num(item)?),
        }
    }
    Ok(out)
}

/// Parse a count preset or list (see the module docs) for the given tasks, in order.
pub fn parse_counts(spec: &str, tasks: &[&Task]) -> Result<Vec<DemoCount>> {
    let err = |reason: String| DataError::Counts { spec: spec.to_string(), reason };
    let paper = |pick: fn(&crate::tasks::CoreTask) -> usize| -> Result<Vec<DemoCount>> {
        tasks
            .iter()
            .map(|t| {
                core_entry(t)
                    .map(|c| DemoCount::Exactly(pick(c)))
                    .ok_or_else(|| err(format!("task {} is not a LIBERO-Core task, so it has no paper count", t.id())))
            })
            .collect()
    };
    let s = spec.trim();
    let counts = match s {
        "all" => vec![DemoCount::All; tasks.len()],
        "full" => paper(|c| c.full)?,
        "lt" => paper(|c| c.lt)?,
        "lt-shuffled" | "lt_shuffled" => paper(|c| c.lt_shuffled)?,
        "pareto" => pareto_counts(tasks.len(), PARETO_ALPHA, PARETO_MIN, PARETO_MAX)
            .map_err(|e| err(e.to_string()))?
            .into_iter()
            .map(DemoCount::Exactly)
            .collect(),
        _ => {
            let mut numbers = Vec::new();
            for item in s.split(',') {
                let n: usize = item.trim().parse().map_err(|_| {
                    err(format!(
                        "'{}' is neither a preset (all, full, lt, lt-shuffled, pareto) nor a count",
                        item.trim()
                    ))
                })?;
                if n == 0 {
                    return Err(err("a count of 0 would drop the task; remove it from the task set instead".into()));
                }
                numbers.push(DemoCount::Exactly(n));
            }
            match numbers.len() {
                1 => vec![numbers[0]; tasks.len()],
                n if n == tasks.len() => numbers,
                n => return Err(err(format!("{n} counts given for {} tasks", tasks.len()))),
            }
        }
    };
    Ok(counts)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ids(tasks: &[&Task]) -> Vec<String> {
        tasks.iter().map(|t| t.id()).collect()
    }

    #[test]
    fn task_sets() {
        assert_eq!(parse_task_set("core").unwrap().len(), 10);
        assert_eq!(parse_task_set(" pretrain ").unwrap().len(), 20);
        assert_eq!(parse_task_set("all").unwrap().len(), 30);
        let sel = parse_task_set("core:4,1").unwrap();
        assert_eq!(
            ids(&sel),
            [
                "libero_object/pick_up_the_ketchup_and_place_it_in_the_basket",
                "libero_spatial/pick_up_the_black_bowl_next_to_the_plate_and_place_it_on_the_plate"
            ]
        );
        assert_eq!(parse_task_set("core:1,3-5").unwrap().len(), 4);
        let explicit =
            parse_task_set("libero_goal/put_the_wine_bottle_on_the_rack, put_the_cream_cheese_in_the_bowl").unwrap();
        assert_eq!(explicit[1].primary_object, "cream_cheese_1");
        let goal = parse_task_set("libero_goal").unwrap();
        assert_eq!(goal.len(), 10);
        assert_eq!(goal[9].name, "put_the_wine_bottle_on_the_rack", "LIBERO's order: task id 9 last");
        assert_eq!(parse_task_set("libero_90").unwrap().len(), 90);
        assert_eq!(parse_task_set("libero_10").unwrap()[2].suite_index, 2);
    }

    #[test]
    fn bad_task_sets_name_the_problem() {
        for (spec, needle) in [
            ("core:0", "out of range"),
            ("core:11", "out of range"),
            ("core:x", "'x' is not a task index"),
            ("core:5-3", "empty"),
            ("core:1,1", "listed twice"),
            ("libero_goal/fly_to_the_moon", "unknown task"),
            ("put_the_wine_bottle_on_the_rack,,core", "empty entry"),
            ("", "empty task set"),
        ] {
            let msg = parse_task_set(spec).unwrap_err().to_string();
            assert!(msg.contains(needle), "{spec}: {msg}");
        }
    }

    #[test]
    fn perturbed_task_sets() {
        let swap = parse_task_set("core@swap").unwrap();
        assert_eq!(swap.len(), 10);
        for (v, c) in swap.iter().zip(CORE_TASKS.iter()) {
            assert_eq!(v.base_id(), c.task.id());
            assert_eq!(v.scene_suite(), format!("{}_swap", c.task.suite.as_str()));
        }
        let sweep = parse_task_set("core:4,5@object_temp_x0.1").unwrap();
        assert_eq!(
            ids(&sweep),
            [
                "libero_object_temp_x0.1/pick_up_the_ketchup_and_place_it_in_the_basket",
                "libero_object_temp_x0.1/pick_up_the_alphabet_soup_and_place_it_in_the_basket"
            ]
        );
        assert_eq!(
            ids(&parse_task_set("core:4@temp_y0.1").unwrap()),
            ids(&parse_task_set("core:4@object_temp_y0.1").unwrap())
        );
        let one = parse_task_set("libero_goal_swap/put_the_wine_bottle_on_the_rack").unwrap();
        assert_eq!(one[0], swap[9]);
        assert_eq!(parse_task_set("libero_goal_swap").unwrap().len(), 10);
        assert_eq!(parse_task_set("libero_goal@object").unwrap()[9].primary_object, "white_bottle_1");
        let msg = ensure_unperturbed(&sweep, "core:4,5@object_temp_x0.1").unwrap_err().to_string();
        assert!(msg.contains("for `vla eval` only"), "{msg}");
        assert!(ensure_unperturbed(&parse_task_set("core").unwrap(), "core").is_ok());
    }

    #[test]
    fn perturbed_variants_without_a_link_are_refused_with_the_reason() {
        for (spec, needle) in [
            ("core@task", "another goal"),
            ("libero_object_task/pick_up_the_ketchup_and_place_it_in_the_basket", "another goal"),
            ("libero_goal_task", "have no link"),
            ("core@object_temp_x0.1", "varies libero_object tasks only"),
            ("core:4@warp", "no perturbed suite libero_object_warp or libero_warp"),
            ("core@", "no perturbation after '@'"),
            ("core@swap@swap", "already a perturbed task"),
            ("libero_object_temp_y0.5", "0 init states"),
            ("libero_goal_with_milk", "has no task of this name"),
        ] {
            let msg = parse_task_set(spec).unwrap_err().to_string();
            assert!(msg.contains(needle), "{spec}: {msg}");
        }
    }

    #[test]
    fn count_presets() {
        let core = parse_task_set("core").unwrap();
        let exact = |v: &[usize]| v.iter().map(|&n| DemoCount::Exactly(n)).collect::<Vec<_>>();
        assert_eq!(parse_counts("lt", &core).unwrap(), exact(&[46, 28, 19, 15, 11, 9, 8, 7, 6, 5]));
        assert_eq!(parse_counts("pareto", &core).unwrap(), parse_counts("lt", &core).unwrap());
        assert_eq!(parse_counts("full", &core).unwrap()[1], DemoCount::Exactly(47));
        assert_eq!(parse_counts("lt-shuffled", &core).unwrap()[3], DemoCount::Exactly(42));
        let two = parse_task_set("core:1,4").unwrap();
        assert_eq!(parse_counts("lt", &two).unwrap(), exact(&[46, 15]));
        assert_eq!(parse_counts("5, 3", &two).unwrap(), exact(&[5, 3]));
        assert_eq!(parse_counts("7", &two).unwrap(), exact(&[7, 7]));
        let pre = parse_task_set("pretrain").unwrap();
        assert_eq!(parse_counts("all", &pre).unwrap(), vec![DemoCount::All; 20]);
        let msg = parse_counts("lt", &pre).unwrap_err().to_string();
        assert!(msg.contains("not a LIBERO-Core task"), "{msg}");
        assert!(parse_counts("5,5,3", &two).unwrap_err().to_string().contains("3 counts given for 2 tasks"));
        assert!(parse_counts("0,1", &two).unwrap_err().to_string().contains("count of 0"));
        assert!(parse_counts("most", &two).unwrap_err().to_string().contains("neither a preset"));
    }
}
