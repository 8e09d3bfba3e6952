//! Checkpoint selection by rollouts (`vla select`): the success of every evaluated
//! checkpoint on a few sampled-layout episodes per task, the pick of the best, and the table.
//!
//! robomimic (Mandlekar et al. 2021, §5) found the checkpoint with the best validation loss often
//! far worse in closed loop than the best one by rollouts, and LIBERO keeps the best of periodic
//! evaluations; here a long run's last checkpoint can be its worst. The best checkpoint has the
//! highest mean success over tasks (the mean of the per-task rates); ties go to the LATER
//! checkpoint (more training, and the one `last` would name when all are equal). Everything here
//! is pure and unit-tested; `cmd/select.rs` runs the episodes.
use super::record::EpisodeRecord;
use super::summary::{pct, EvalSummary};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Format version of `selection.json`.
pub const SELECTION_VERSION: u32 = 1;

/// The tie rule, as `selection.json` and the table state it.
pub const TIE_RULE: &str = "highest mean success over tasks; ties go to the later checkpoint";

/// Mean successes closer than this are a tie (they are means of small fractions).
const TIE_EPS: f64 = 1e-9;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TaskResult {
    /// `suite/name`.
    pub task: String,
    /// `T4` for Core task 4, else the task name.
    pub label: String,
    pub successes: usize,
    /// Finished episodes.
    pub n: usize,
    /// `Reset::Sampled` seeds of the finished episodes, by episode.
    pub layout_seeds: Vec<u64>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CheckpointResult {
    pub step: usize,
    /// The checkpoint directory name, `ckpt-<step>`.
    pub checkpoint: String,
    pub tasks: Vec<TaskResult>,
    /// Mean over tasks with finished episodes of successes / n.
    pub mean_success: Option<f64>,
    pub planned: usize,
    /// Episodes that failed to run, and planned episodes without any record.
    pub failed: usize,
    pub missing: usize,
}

impl CheckpointResult {
    /// The row of one checkpoint from its evaluation report and episode records.
    pub fn from_summary(step: usize, checkpoint: &str, s: &EvalSummary, records: &[EpisodeRecord]) -> Self {
        let tasks: Vec<TaskResult> = s
            .tasks
            .iter()
            .map(|t| {
                let mut mine: Vec<&EpisodeRecord> =
                    records.iter().filter(|r| r.task == t.task && r.error.is_none()).collect();
                mine.sort_by_key(|r| (r.seed, r.episode));
                TaskResult {
                    task: t.task.clone(),
                    label: t.label.clone(),
                    successes: t.counts.n_succ,
                    n: t.ran,
                    layout_seeds: mine.iter().filter_map(|r| r.layout_seed).collect(),
                }
            })
            .collect();
        let rates: Vec<f64> = tasks.iter().filter(|t| t.n > 0).map(|t| t.successes as f64 / t.n as f64).collect();
        Self {
            step,
            checkpoint: checkpoint.to_string(),
            mean_success: (!rates.is_empty()).then(|| rates.iter().sum::<f64>() / rates.len() as f64),
            tasks,
            planned: s.planned,
            failed: s.failed,
            missing: s.missing,
        }
    }
}

/// The step of the best checkpoint: highest mean success, ties to the later step; `None` when
/// no checkpoint finished an episode.
pub fn pick_best(rows: &[CheckpointResult]) -> Option<usize> {
    let mut best: Option<(f64, usize)> = None;
    for r in rows {
        let Some(m) = r.mean_success else { continue };
        best = match best {
            Some((bm, bs)) if m < bm - TIE_EPS || (m <= bm + TIE_EPS && r.step < bs) => Some((bm, bs)),
            _ => Some((m, r.step)),
        };
    }
    best.map(|(_, s)| s)
}

/// `selection.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Selection {
    pub version: u32,
    pub run: String,
    pub tasks: Vec<String>,
    /// Sampled-layout episodes per task and checkpoint.
    pub episodes: usize,
    pub seed: u64,
    pub step_limit: String,
    /// How the episodes start (the same layouts for every checkpoint).
    pub starts: String,
    pub rule: String,
    /// By step, ascending.
    pub checkpoints: Vec<CheckpointResult>,
    /// Step of the best checkpoint.
    pub best: Option<usize>,
}

impl Selection {
    /// The table (`selection.md`, also printed): one row per checkpoint, `successes/n` per task.
    pub fn to_markdown(&self) -> String {
        let mut labels: Vec<(String, String)> = Vec::new();
        for r in &self.checkpoints {
            for t in &r.tasks {
                if !labels.iter().any(|(id, _)| *id == t.task) {
                    labels.push((t.task.clone(), t.label.clone()));
                }
            }
        }
        let mut o = format!(
            "# Checkpoint selection: {}\n\n{} sampled-layout episodes per task (seed {}, never an official init state), step limit {}.\n\n",
            self.run, self.episodes, self.seed, self.step_limit
        );
        o += &format!(
            "| step | {} | mean success % | |\n",
            labels.iter().map(|l| l.1.as_str()).collect::<Vec<_>>().join(" | ")
        );
        o += &format!("|---:|{}---:|---|\n", "---:|".repeat(labels.len()));
        for r in &self.checkpoints {
            let by: BTreeMap<&str, &TaskResult> = r.tasks.iter().map(|t| (t.task.as_str(), t)).collect();
            let cells: Vec<String> = labels
                .iter()
                .map(|(id, _)| by.get(id.as_str()).map(|t| format!("{}/{}", t.successes, t.n)).unwrap_or("-".into()))
                .collect();
            let mut note = if Some(r.step) == self.best { "**best**".to_string() } else { String::new() };
            if r.failed + r.missing > 0 {
                note += &format!(" {} failed, {} missing", r.failed, r.missing);
            }
            o += &format!("| {} | {} | {} | {} |\n", r.step, cells.join(" | "), pct(r.mean_success), note.trim());
        }
        o += &match self.best {
            Some(s) => format!("\nbest: step {s} ({}).\n", self.rule),
            None => "\nno checkpoint finished an episode: no best.\n".to_string(),
        };
        o
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(step: usize, per_task: &[(usize, usize)]) -> CheckpointResult {
        let tasks: Vec<TaskResult> = per_task
            .iter()
            .enumerate()
            .map(|(i, &(s, n))| TaskResult {
                task: format!("libero_goal/t{i}"),
                label: format!("T{}", i + 1),
                successes: s,
                n,
                layout_seeds: (0..n as u64).collect(),
            })
            .collect();
        let rates: Vec<f64> = tasks.iter().filter(|t| t.n > 0).map(|t| t.successes as f64 / t.n as f64).collect();
        CheckpointResult {
            step,
            checkpoint: crate::rundir::ckpt_name(step),
            mean_success: (!rates.is_empty()).then(|| rates.iter().sum::<f64>() / rates.len() as f64),
            tasks,
            planned: per_task.len() * 5,
            failed: 0,
            missing: 0,
        }
    }

    #[test]
    fn the_best_has_the_highest_mean_and_ties_go_to_the_later_checkpoint() {
        let rows = vec![row(1000, &[(2, 5), (1, 5)]), row(2000, &[(4, 5), (3, 5)]), row(3000, &[(1, 5), (0, 5)])];
        assert_eq!(pick_best(&rows), Some(2000), "the last checkpoint is not the best");
        // 3/5 + 4/5 and 4/5 + 3/5: a tie, so the later one.
        let tie = vec![row(1000, &[(3, 5), (4, 5)]), row(2000, &[(4, 5), (3, 5)]), row(1500, &[(0, 5), (0, 5)])];
        assert_eq!(pick_best(&tie), Some(2000));
        // Order of the rows does not matter.
        let rev: Vec<CheckpointResult> = tie.iter().rev().cloned().collect();
        assert_eq!(pick_best(&rev), Some(2000));
        // All zero: the latest.
        assert_eq!(pick_best(&[row(10, &[(0, 5)]), row(20, &[(0, 5)])]), Some(20));
        // A checkpoint without finished episodes is never picked.
        assert_eq!(pick_best(&[row(10, &[(1, 5)]), row(20, &[(0, 0)])]), Some(10));
        assert_eq!(pick_best(&[row(20, &[(0, 0)])]), None);
        assert_eq!(pick_best(&[]), None);
    }

    #[test]
    fn the_table_has_a_row_per_checkpoint_and_marks_the_best() {
        let mut bad = row(3000, &[(1, 4), (0, 5)]);
        bad.failed = 1;
        let s = Selection {
            version: SELECTION_VERSION,
            run: "runs/x".into(),
            tasks: vec!["libero_goal/t0".into(), "libero_goal/t1".into()],
            episodes: 5,
            seed: 0,
            step_limit: "350".into(),
            starts: "sampled".into(),
            rule: TIE_RULE.into(),
            checkpoints: vec![row(1000, &[(2, 5), (1, 5)]), row(2000, &[(4, 5), (3, 5)]), bad],
            best: Some(2000),
        };
        let md = s.to_markdown();
        let lines: Vec<&str> = md.lines().filter(|l| l.starts_with('|')).collect();
        assert_eq!(lines.len(), 2 + 3, "{md}");
        assert_eq!(lines[0], "| step | T1 | T2 | mean success % | |");
        assert_eq!(lines[3], "| 2000 | 4/5 | 3/5 | 70.0 | **best** |");
        assert!(lines[4].starts_with("| 3000 | 1/4 | 0/5 | 12.5 | 1 failed, 0 missing |"), "{md}");
        assert!(md.contains("ties go to the later checkpoint"), "{md}");
        let back: Selection = serde_json::from_str(&serde_json::to_string(&s).unwrap()).unwrap();
        assert_eq!(back, s);
    }
}
