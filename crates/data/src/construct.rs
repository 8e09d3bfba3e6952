//! Long-tail dataset construction (paper §III-B): the truncated Pareto count rule, the
//! seeded choice of which demonstrations each task keeps, and the head / tail split
//! (top 30% of tasks by demo count). The result is a [`DatasetSpec`] (task → kept demo
//! ids) that is saved with every run so the exact training set can be rebuilt.

use std::path::Path;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::error::{DataError, Result};
use crate::hash::fnv1a_str;
use crate::json_io::{read_json, write_json_atomic};
use crate::task_set::DemoCount;

/// Pareto shape of the paper's code.
pub const PARETO_ALPHA: f64 = 0.7;
/// Fewest demonstrations a task gets (the last tail task).
pub const PARETO_MIN: usize = 5;
/// Most demonstrations a task gets (the first head task).
pub const PARETO_MAX: usize = 46;
/// Fraction of tasks (by count, descending) that form the head.
pub const HEAD_FRACTION: f64 = 0.3;

/// Per-task counts from the truncated Pareto inverse CDF:
/// u_k = k / (n − 1) for k = 0..n (u = 0 when n = 1),
/// x_k = min / (1 − u_k (1 − (min/max)^α))^(1/α), rounded half away from zero and
/// sorted descending. With the defaults and n = 10 this gives 46, 28, 19, 15, 11, 9, 8, 7,
/// 6, 5 (truncating instead of rounding would not).
pub fn pareto_counts(n_tasks: usize, alpha: f64, min: usize, max: usize) -> Result<Vec<usize>> {
    let bad = |name, value: String, reason: &str| DataError::InvalidParameter { name, value, reason: reason.into() };
    if n_tasks == 0 {
        return Err(bad("n_tasks", "0".into(), "need at least one task"));
    }
    if !(alpha.is_finite() && alpha > 0.0) {
        return Err(bad("alpha", alpha.to_string(), "the Pareto shape must be positive and finite"));
    }
    if min == 0 || min > max {
        return Err(bad("min", min.to_string(), &format!("need 1 <= min <= max (max = {max})")));
    }
    let ratio = (min as f64 / max as f64).powf(alpha);
    let mut counts: Vec<usize> = (0..n_tasks)
        .map(|k| {
            let u = if n_tasks == 1 { 0.0 } else { k as f64 / (n_tasks - 1) as f64 };
            let x = min as f64 / (1.0 - u * (1.0 - ratio)).powf(1.0 / alpha);
            x.round() as usize
        })
        .collect();
    counts.sort_unstable_by(|a, b| b.cmp(a));
    Ok(counts)
}

/// Number of head tasks among `n_tasks`: round(fraction · n) (half away from zero),
/// clamped to [1, n − 1] when n ≥ 2 so both head and tail are non-empty (3 of 10 for the
/// paper's 30%; 2 of 6 for its real-world set). 0 or 1 tasks: all head.
pub fn head_count(n_tasks: usize, fraction: f64) -> usize {
    if n_tasks < 2 {
        return n_tasks;
    }
    ((fraction * n_tasks as f64).round() as usize).clamp(1, n_tasks - 1)
}

/// Indices (into the task list) of the head and tail tasks.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct HeadTail {
    pub head: Vec<usize>,
    pub tail: Vec<usize>,
}

/// Split tasks by demo count: the [`head_count`] largest are the head (ties broken by
/// list order, earlier first); both lists are returned in list order.
pub fn split_head_tail(counts: &[usize], fraction: f64) -> HeadTail {
    let mut order: Vec<usize> = (0..counts.len()).collect();
    order.sort_by(|&a, &b| counts[b].cmp(&counts[a]).then(a.cmp(&b)));
    let n_head = head_count(counts.len(), fraction);
    let mut head = order[..n_head].to_vec();
    let mut tail = order[n_head..].to_vec();
    head.sort_unstable();
    tail.sort_unstable();
    HeadTail { head, tail }
}

/// The demonstrations one task has on disk.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct AvailableDemos {
    /// Task id, `suite/name`.
    pub task: String,
    /// Demo ids in file order (e.g. HDF5 group names `demo_0`, `demo_1`, ...).
    pub demos: Vec<String>,
}

/// What one task keeps.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct TaskSelection {
    pub task: String,
    /// Demos available when the spec was built.
    pub available: usize,
    pub requested: DemoCount,
    /// Whether the task is in the head (top 30% by kept count).
    pub head: bool,
    /// Kept demo ids, in file order: the demos the run trains on.
    pub demos: Vec<String>,
    /// Demos of the selection held out for the validation loss (`data.val_demos`, see
    /// [`crate::holdout`]), in file order; never trained on. Absent from the JSON when empty.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub val_demos: Vec<String>,
}

/// The exact training set of a run: task → kept demo ids.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct DatasetSpec {
    pub seed: u64,
    pub tasks: Vec<TaskSelection>,
}

/// Keep `counts[i]` demos of task i, a seeded uniform subset kept in file order. Each
/// task draws from its own ChaCha8 stream (seed, FNV-1a of the task id), so a task's
/// subset does not depend on which other tasks are in the list.
pub fn select_demos(available: &[AvailableDemos], counts: &[DemoCount], seed: u64) -> Result<DatasetSpec> {
    if available.len() != counts.len() {
        return Err(DataError::InvalidParameter {
            name: "counts",
            value: format!("{} entries", counts.len()),
            reason: format!("need one count per task ({} tasks)", available.len()),
        });
    }
    let mut kept_lists = Vec::with_capacity(available.len());
    for (i, (av, count)) in available.iter().zip(counts).enumerate() {
        if available[..i].iter().any(|o| o.task == av.task) {
            return Err(DataError::InvalidParameter {
                name: "tasks",
                value: av.task.clone(),
                reason: "task listed twice".into(),
            });
        }
        for (j, d) in av.demos.iter().enumerate() {
            if av.demos[..j].contains(d) {
                return Err(DataError::InvalidParameter {
                    name: "demo ids",
                    value: d.clone(),
                    reason: format!("listed twice for task {}", av.task),
                });
            }
        }
        let n = av.demos.len();
        let kept: Vec<String> = match *count {
            DemoCount::All => av.demos.clone(),
            DemoCount::Exactly(k) if k > n => {
                return Err(DataError::NotEnoughDemos { task: av.task.clone(), requested: k, available: n })
            }
            DemoCount::Exactly(k) => {
                let mut rng = ChaCha8Rng::seed_from_u64(seed);
                rng.set_stream(fnv1a_str(&av.task));
                let mut idx = rand::seq::index::sample(&mut rng, n, k).into_vec();
                idx.sort_unstable();
                idx.into_iter().map(|i| av.demos[i].clone()).collect()
            }
        };
        kept_lists.push(kept);
    }
    let kept_counts: Vec<usize> = kept_lists.iter().map(Vec::len).collect();
    let split = split_head_tail(&kept_counts, HEAD_FRACTION);
    let tasks = available
        .iter()
        .zip(counts)
        .zip(kept_lists)
        .enumerate()
        .map(|(i, ((av, &requested), demos))| TaskSelection {
            task: av.task.clone(),
            available: av.demos.len(),
            requested,
            head: split.head.contains(&i),
            demos,
            val_demos: Vec::new(),
        })
        .collect();
    Ok(DatasetSpec { seed, tasks })
}

impl DatasetSpec {
    /// The selection of one task by id.
    pub fn task(&self, id: &str) -> Option<&TaskSelection> {
        self.tasks.iter().find(|t| t.task == id)
    }

    /// Kept demo count per task, in list order.
    pub fn demo_counts(&self) -> Vec<usize> {
        self.tasks.iter().map(|t| t.demos.len()).collect()
    }

    pub fn total_demos(&self) -> usize {
        self.tasks.iter().map(|t| t.demos.len()).sum()
    }

    /// Head / tail indices as stored in the spec.
    pub fn head_tail(&self) -> HeadTail {
        let (head, tail): (Vec<usize>, Vec<usize>) = (0..self.tasks.len()).partition(|&i| self.tasks[i].head);
        HeadTail { head, tail }
    }

    /// Write as JSON (temporary file + rename).
    pub fn save(&self, path: &Path) -> Result<()> {
        write_json_atomic(path, self)
    }

    /// Read a saved spec, checking it is consistent (unique tasks and demo ids, kept plus
    /// held-out count matching the request and not above the available count).
    pub fn load(path: &Path) -> Result<DatasetSpec> {
        let spec: DatasetSpec = read_json(path)?;
        let fail = |value: String, reason: String| DataError::InvalidParameter {
            name: "dataset spec",
            value: format!("{} ({value})", path.display()),
            reason,
        };
        for (i, t) in spec.tasks.iter().enumerate() {
            if spec.tasks[..i].iter().any(|o| o.task == t.task) {
                return Err(fail(t.task.clone(), "task listed twice".into()));
            }
            let selected = t.demos.len() + t.val_demos.len();
            if selected > t.available || matches!(t.requested, DemoCount::Exactly(k) if k != selected) {
                return Err(fail(
                    t.task.clone(),
                    format!(
                        "keeps {} demos (+ {} held out) of {} available, requested {:?}",
                        t.demos.len(),
                        t.val_demos.len(),
                        t.available,
                        t.requested
                    ),
                ));
            }
            let all: Vec<&String> = t.demos.iter().chain(&t.val_demos).collect();
            if let Some(d) = all.iter().enumerate().find(|(j, d)| all[..*j].contains(d)).map(|(_, d)| d) {
                return Err(fail(t.task.clone(), format!("demo {d} kept twice")));
            }
        }
        Ok(spec)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pareto_rule_gives_the_paper_counts() {
        let c = pareto_counts(10, PARETO_ALPHA, PARETO_MIN, PARETO_MAX).unwrap();
        assert_eq!(c, [46, 28, 19, 15, 11, 9, 8, 7, 6, 5]);
        assert_eq!(pareto_counts(1, 0.7, 5, 46).unwrap(), [5]);
        assert_eq!(pareto_counts(2, 0.7, 5, 46).unwrap(), [46, 5]);
        assert_eq!(pareto_counts(3, 1.0, 7, 7).unwrap(), [7, 7, 7]);
        assert!(pareto_counts(0, 0.7, 5, 46).is_err());
        assert!(pareto_counts(10, 0.0, 5, 46).is_err());
        assert!(pareto_counts(10, f64::NAN, 5, 46).is_err());
        assert!(pareto_counts(10, 0.7, 50, 46).is_err());
        assert!(pareto_counts(10, 0.7, 0, 46).is_err());
    }

    #[test]
    fn head_is_top_thirty_percent() {
        assert_eq!(head_count(10, HEAD_FRACTION), 3);
        assert_eq!(head_count(6, HEAD_FRACTION), 2);
        assert_eq!(head_count(2, HEAD_FRACTION), 1);
        assert_eq!(head_count(1, HEAD_FRACTION), 1);
        let split = split_head_tail(&[46, 28, 19, 15, 11, 9, 8, 7, 6, 5], HEAD_FRACTION);
        assert_eq!(split.head, [0, 1, 2]);
        assert_eq!(split.tail, [3, 4, 5, 6, 7, 8, 9]);
        // LT-Shuffled in Table 1 order: ketchup (42), bowl next to plate (29), soup (21).
        let split = split_head_tail(&[29, 10, 8, 42, 21, 15, 5, 6, 7, 12], HEAD_FRACTION);
        assert_eq!(split.head, [0, 3, 4]);
        // Ties go to the earlier task.
        assert_eq!(split_head_tail(&[5, 5, 5, 5], 0.5).head, [0, 1]);
    }

    fn avail(task: &str, n: usize) -> AvailableDemos {
        AvailableDemos { task: task.into(), demos: (0..n).map(|i| format!("demo_{i}")).collect() }
    }

    #[test]
    fn selection_is_seeded_subset_in_file_order() {
        let av = vec![avail("s/a", 50), avail("s/b", 50), avail("s/c", 8)];
        let counts = [DemoCount::Exactly(46), DemoCount::Exactly(5), DemoCount::All];
        let spec = select_demos(&av, &counts, 7).unwrap();
        assert_eq!(spec.demo_counts(), [46, 5, 8]);
        assert_eq!(spec.total_demos(), 59);
        for sel in &spec.tasks {
            let pos: Vec<usize> = sel.demos.iter().map(|d| av[0].demos.iter().position(|x| x == d).unwrap()).collect();
            assert!(pos.windows(2).all(|w| w[0] < w[1]), "not in file order / duplicated: {pos:?}");
        }
        assert_eq!(spec.head_tail(), HeadTail { head: vec![0], tail: vec![1, 2] });
        assert_eq!(select_demos(&av, &counts, 7).unwrap(), spec);
        let other = select_demos(&av, &counts, 8).unwrap();
        assert_ne!(other.tasks[1].demos, spec.tasks[1].demos);
        // A task's subset does not depend on the other tasks in the list.
        let alone = select_demos(&av[1..2], &counts[1..2], 7).unwrap();
        assert_eq!(alone.tasks[0].demos, spec.tasks[1].demos);
    }

    #[test]
    fn selection_errors_name_task_and_numbers() {
        let av = vec![avail("libero_goal/put_the_wine_bottle_on_the_rack", 4)];
        let msg = select_demos(&av, &[DemoCount::Exactly(5)], 0).unwrap_err().to_string();
        assert!(msg.contains("put_the_wine_bottle_on_the_rack") && msg.contains('5') && msg.contains('4'), "{msg}");
        assert!(select_demos(&av, &[], 0).is_err());
        let dup = vec![avail("t", 2), avail("t", 2)];
        assert!(select_demos(&dup, &[DemoCount::All, DemoCount::All], 0).is_err());
        let dup_demo = vec![AvailableDemos { task: "t".into(), demos: vec!["d".into(), "d".into()] }];
        assert!(select_demos(&dup_demo, &[DemoCount::All], 0).is_err());
    }

    #[test]
    fn spec_round_trips_through_json() {
        let spec = select_demos(&[avail("s/a", 10)], &[DemoCount::Exactly(3)], 1).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("dataset_spec.json");
        spec.save(&path).unwrap();
        assert_eq!(DatasetSpec::load(&path).unwrap(), spec);
        let mut broken = spec.clone();
        broken.tasks[0].demos.pop();
        broken.save(&path).unwrap();
        let msg = DatasetSpec::load(&path).unwrap_err().to_string();
        assert!(msg.contains("dataset_spec.json") && msg.contains("keeps 2 demos"), "{msg}");
    }
}
