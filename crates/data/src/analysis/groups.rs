//! Head and tail tasks of an evaluation (paper §III-B: the top 30% of tasks by training demo count
//! form the head, the rest the tail).
//!
//! LIBERO-Core tasks are always grouped by the LIBERO-Core-LT counts: T1-T3 head, T4-T10 tail,
//! for every run, as the paper's tables do (a FULL run's own counts would make T2, T5, T7 the
//! head, and FULL vs LT would then compare different task groups): [`Grouping::with_core_lt_groups`]
//! keeps the demo counts and regroups. Runs on other tasks (e.g. pretraining) are grouped by their
//! own counts. Evaluated tasks the policy never trained on are `other`.
//!
//! Where an evaluated policy's counts come from (its run's `dataset_spec.json`, else its run
//! config, else the LIBERO-Core-LT counts for the scripted experts and the zero policy) is the
//! application's part: `train::eval::groups::for_checkpoint`.
use crate::construct::{split_head_tail, DatasetSpec, HEAD_FRACTION};
use crate::task_set::{parse_counts, parse_task_set, DemoCount};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Group {
    Head,
    Tail,
    Other,
}

impl Group {
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Head => "head",
            Self::Tail => "tail",
            Self::Other => "other",
        }
    }
}

/// Training demo count and group of every task the policy trained on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Grouping {
    /// Where the counts came from (for the report).
    pub source: String,
    /// Task id → (training demos, group).
    pub tasks: BTreeMap<String, (usize, Group)>,
}

impl Grouping {
    /// Head = top 30% of `counts` (ties by list order), like the dataset construction.
    pub fn from_counts(counts: &[(String, usize)], source: impl Into<String>) -> Self {
        let n: Vec<usize> = counts.iter().map(|c| c.1).collect();
        let ht = split_head_tail(&n, HEAD_FRACTION);
        let tasks = counts
            .iter()
            .enumerate()
            .map(|(i, (id, c))| (id.clone(), (*c, if ht.head.contains(&i) { Group::Head } else { Group::Tail })))
            .collect();
        Self { source: source.into(), tasks }
    }

    /// LIBERO-Core-LT (paper Table 1): tasks 1-3 head, 4-10 tail.
    pub fn libero_core_lt() -> Self {
        let counts: Vec<(String, usize)> = crate::tasks::CORE_TASKS.iter().map(|c| (c.task.id(), c.lt)).collect();
        Self::from_counts(&counts, "LIBERO-Core-LT counts (paper Table 1)")
    }

    /// A run's saved selection, with the head flags it was built with.
    pub fn from_spec(spec: &DatasetSpec, source: impl Into<String>) -> Self {
        let tasks = spec
            .tasks
            .iter()
            .map(|t| (t.task.clone(), (t.demos.len(), if t.head { Group::Head } else { Group::Tail })))
            .collect();
        Self { source: source.into(), tasks }
    }

    /// Core tasks regrouped by the LIBERO-Core-LT counts (T1-T3 head), their demo counts kept;
    /// unchanged when any trained task is not a Core task.
    pub fn with_core_lt_groups(mut self) -> Self {
        let lt = Self::libero_core_lt();
        if self.tasks.is_empty() || !self.tasks.keys().all(|id| lt.tasks.contains_key(id)) {
            return self;
        }
        for (id, (_, g)) in self.tasks.iter_mut() {
            *g = lt.group(id);
        }
        self.source = format!(
            "the LIBERO-Core-LT counts (T1-T3 head, as in the paper, for every Core run); demos from {}",
            self.source
        );
        self
    }

    /// The grouping by a task set and its counts as a run config names them (`data.tasks`,
    /// `data.counts`, see `crate::task_set`); `None` when either does not parse or a count is
    /// `all` (the demos found, unknown here).
    pub fn from_task_set(tasks: &str, counts: &str) -> Option<Self> {
        let set = parse_task_set(tasks).ok()?;
        let mut list = Vec::new();
        for (t, c) in set.iter().zip(parse_counts(counts, &set).ok()?) {
            match c {
                DemoCount::Exactly(n) => list.push((t.id(), n)),
                DemoCount::All => return None,
            }
        }
        Some(Self::from_counts(&list, format!("run config data.tasks = {tasks:?}, data.counts = {counts:?}")))
    }

    pub fn group(&self, task_id: &str) -> Group {
        self.tasks.get(task_id).map(|t| t.1).unwrap_or(Group::Other)
    }

    pub fn count(&self, task_id: &str) -> Option<usize> {
        self.tasks.get(task_id).map(|t| t.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lt_head_is_tasks_1_to_3() {
        let g = Grouping::libero_core_lt();
        for c in &crate::tasks::CORE_TASKS {
            let want = if c.index <= 3 { Group::Head } else { Group::Tail };
            assert_eq!(g.group(&c.task.id()), want, "task {}", c.index);
            assert_eq!(g.count(&c.task.id()), Some(c.lt));
        }
        assert_eq!(g.group("libero_object/pick_up_the_milk_and_place_it_in_the_basket"), Group::Other);
    }

    #[test]
    fn core_counts_are_regrouped_by_lt_and_other_tasks_keep_their_own_split() {
        // FULL counts would make T2, T5, T7 (47 demos each) the head; the regrouping keeps T1-T3.
        let full: Vec<(String, usize)> = crate::tasks::CORE_TASKS.iter().map(|c| (c.task.id(), c.full)).collect();
        let g = Grouping::from_counts(&full, "FULL").with_core_lt_groups();
        for core in &crate::tasks::CORE_TASKS {
            let want = if core.index <= 3 { Group::Head } else { Group::Tail };
            assert_eq!(g.group(&core.task.id()), want, "task {}", core.index);
            assert_eq!(g.count(&core.task.id()), Some(core.full));
        }
        assert!(g.source.contains("LIBERO-Core-LT") && g.source.ends_with("FULL"), "{}", g.source);
        // Non-Core runs keep their own split.
        let own =
            Grouping::from_counts(&[("a/x".to_string(), 9), ("a/y".to_string(), 1)], "test").with_core_lt_groups();
        assert_eq!(own.group("a/x"), Group::Head);
        assert_eq!(own.group("a/y"), Group::Tail);
        assert_eq!(own.source, "test");
    }

    #[test]
    fn counts_from_a_task_set() {
        let g = Grouping::from_task_set("core:4,5,6", "3,9,1").unwrap();
        let t = |i: usize| crate::tasks::CORE_TASKS[i - 1].task.id();
        // By their own counts T5 (9 demos) is the head.
        assert_eq!(g.group(&t(5)), Group::Head);
        assert_eq!(g.count(&t(6)), Some(1));
        assert_eq!(g.group(&t(1)), Group::Other);
        assert!(g.source.contains("core:4,5,6") && g.source.contains("3,9,1"), "{}", g.source);
        assert_eq!(Grouping::from_task_set("core", "all"), None);
        assert_eq!(Grouping::from_task_set("no such set", "full"), None);
    }
}
