//! The sample order of one epoch, a pure function of (entries, sampling, seed, epoch).
//!
//! - Natural: every frame of every entry exactly once, shuffled (the baseline; with APA
//!   the entries include the augmented demos, paper §IV Step 3).
//! - Re-sampled (paper §III-C, Eq. 2, after Kang et al.): each sample picks task j with
//!   p_j = n_j^q / Σ_i n_i^q, n_j = number of demo ENTRIES of task j, then one of its
//!   entries uniformly, then a frame of that entry uniformly; an epoch has as many
//!   samples as the natural epoch over the same entries.
//!
//! The generator is ChaCha8 seeded with `seed` on stream `epoch`, so any epoch can be
//! regenerated on its own (what makes `stream::SampleStream` resumable).

use rand::distr::{weighted::WeightedIndex, Distribution};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::error::{DataError, Result};

/// One demonstration the stream can draw frames from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct DemoEntry {
    /// Task index (into the caller's task list); Eq. 2 counts entries per task.
    pub task: usize,
    /// Instruction id (into the caller's instruction table; augmented demos have their own).
    pub instruction: usize,
    /// Number of frames that start samples: the demo's frames, or its first ones only for an
    /// augmented demo under [`crate::chunk_starts::AugmentedChunks::Inside`].
    pub len: usize,
    /// Source file index (into the caller's file list).
    pub file: usize,
    /// Demo index within that file.
    pub demo: usize,
    /// True for APA-generated demos.
    pub augmented: bool,
}

/// How samples are drawn.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Sampling {
    Natural,
    Resampled { q: f64 },
}

/// Eq. 2: p_j = n_j^q / Σ_i n_i^q over tasks with n_j > 0 (tasks with no demos get 0,
/// also at q = 0). q must lie in [0, 1].
pub fn resample_probabilities(demo_counts: &[usize], q: f64) -> Result<Vec<f64>> {
    if !(0.0..=1.0).contains(&q) {
        return Err(DataError::InvalidParameter {
            name: "q",
            value: q.to_string(),
            reason: "the re-sampling exponent must lie in [0, 1]".into(),
        });
    }
    let w: Vec<f64> = demo_counts.iter().map(|&n| if n == 0 { 0.0 } else { (n as f64).powf(q) }).collect();
    let total: f64 = w.iter().sum();
    if total <= 0.0 {
        return Err(DataError::Stream { reason: "no task has any demonstration".into() });
    }
    Ok(w.into_iter().map(|x| x / total).collect())
}

/// Number of entries of each task, indexed by task (length = max task index + 1).
pub fn demos_per_task(entries: &[DemoEntry]) -> Vec<usize> {
    let n_tasks = entries.iter().map(|e| e.task + 1).max().unwrap_or(0);
    let mut counts = vec![0; n_tasks];
    for e in entries {
        counts[e.task] += 1;
    }
    counts
}

/// Upper bound on task indices (they index dense per-task tables).
pub const MAX_TASKS: usize = 1 << 16;

fn validate(entries: &[DemoEntry], sampling: Sampling) -> Result<usize> {
    let bad = |reason: String| DataError::Stream { reason };
    if entries.is_empty() {
        return Err(bad("no demo entries".into()));
    }
    let mut total = 0usize;
    for (i, e) in entries.iter().enumerate() {
        if e.task >= MAX_TASKS {
            return Err(bad(format!("entry {i} has task index {} (at most {MAX_TASKS} tasks)", e.task)));
        }
        if e.len == 0 {
            return Err(bad(format!("entry {i} (file {}, demo {}) has no frames", e.file, e.demo)));
        }
        total += e.len;
    }
    if u32::try_from(total).is_err() || u32::try_from(entries.len()).is_err() {
        return Err(bad(format!("{total} frames in {} entries exceed the u32 index space", entries.len())));
    }
    if let Sampling::Resampled { q } = sampling {
        resample_probabilities(&demos_per_task(entries), q)?;
    }
    Ok(total)
}

fn epoch_rng(seed: u64, epoch: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(epoch);
    rng
}

/// What an epoch is drawn from: validated entries and, for re-sampling, the Eq. 2 task
/// distribution and each task's entries. Built once per stream.
#[derive(Debug, Clone)]
pub(crate) struct EpochPlan {
    kind: Plan,
    /// Samples per epoch (= total frames).
    pub(crate) total: usize,
}

#[derive(Debug, Clone)]
enum Plan {
    Natural,
    Resampled { pick_task: WeightedIndex<f64>, by_task: Vec<Vec<u32>> },
}

impl EpochPlan {
    pub(crate) fn new(entries: &[DemoEntry], sampling: Sampling) -> Result<EpochPlan> {
        let total = validate(entries, sampling)?;
        let kind = match sampling {
            Sampling::Natural => Plan::Natural,
            Sampling::Resampled { q } => {
                let p = resample_probabilities(&demos_per_task(entries), q)?;
                let pick_task = WeightedIndex::new(&p).map_err(|e| DataError::Stream { reason: e.to_string() })?;
                let mut by_task: Vec<Vec<u32>> = vec![Vec::new(); p.len()];
                for (i, e) in entries.iter().enumerate() {
                    by_task[e.task].push(i as u32);
                }
                Plan::Resampled { pick_task, by_task }
            }
        };
        Ok(EpochPlan { kind, total })
    }

    /// The epoch's order; `entries` must be those the plan was built from.
    pub(crate) fn draw(&self, entries: &[DemoEntry], seed: u64, epoch: u64) -> Vec<(u32, u32)> {
        let total = self.total;
        let mut rng = epoch_rng(seed, epoch);
        match &self.kind {
            Plan::Natural => {
                let mut order: Vec<(u32, u32)> = Vec::with_capacity(total);
                for (i, e) in entries.iter().enumerate() {
                    order.extend((0..e.len as u32).map(|f| (i as u32, f)));
                }
                order.shuffle(&mut rng);
                order
            }
            Plan::Resampled { pick_task, by_task } => (0..total)
                .map(|_| {
                    // Tasks drawn have weight > 0, hence at least one entry.
                    let demos = &by_task[pick_task.sample(&mut rng)];
                    let entry = demos[rng.random_range(0..demos.len())];
                    let frame = rng.random_range(0..entries[entry as usize].len as u32);
                    (entry, frame)
                })
                .collect(),
        }
    }
}

/// The full sample order of one epoch as (entry, frame) pairs: a pure function of its
/// arguments (what `stream::SampleStream` replays).
pub fn epoch_order(entries: &[DemoEntry], sampling: Sampling, seed: u64, epoch: u64) -> Result<Vec<(u32, u32)>> {
    Ok(EpochPlan::new(entries, sampling)?.draw(entries, seed, epoch))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn entries(counts: &[usize]) -> Vec<DemoEntry> {
        let mut out = Vec::new();
        for (task, &n) in counts.iter().enumerate() {
            for demo in 0..n {
                let len = 20 + 13 * task + (demo * 7) % 11;
                out.push(DemoEntry { task, instruction: task, len, file: task, demo, augmented: false });
            }
        }
        out
    }

    #[test]
    fn probabilities_follow_eq_2() {
        let p = resample_probabilities(&[4, 1], 0.5).unwrap();
        assert!((p[0] - 2.0 / 3.0).abs() < 1e-12 && (p[1] - 1.0 / 3.0).abs() < 1e-12);
        assert_eq!(resample_probabilities(&[46, 5], 1.0).unwrap(), [46.0 / 51.0, 5.0 / 51.0]);
        assert_eq!(resample_probabilities(&[46, 0, 5], 0.0).unwrap(), [0.5, 0.0, 0.5]);
        for q in [-0.1, 1.5, f64::NAN] {
            assert!(resample_probabilities(&[1, 2], q).is_err(), "q = {q}");
        }
        assert!(resample_probabilities(&[0, 0], 0.5).is_err());
    }

    #[test]
    fn natural_epoch_covers_every_frame_once() {
        let entries = entries(&[5, 3, 2]);
        for epoch in 0..3u64 {
            let order = epoch_order(&entries, Sampling::Natural, 3, epoch).unwrap();
            let mut seen: Vec<Vec<u32>> = entries.iter().map(|e| vec![0; e.len]).collect();
            for &(e, f) in &order {
                seen[e as usize][f as usize] += 1;
            }
            assert!(seen.iter().flatten().all(|&c| c == 1), "epoch {epoch}: a frame missed or repeated");
        }
        // Epochs are shuffled differently, and not left in index order.
        let e0 = epoch_order(&entries, Sampling::Natural, 3, 0).unwrap();
        let e1 = epoch_order(&entries, Sampling::Natural, 3, 1).unwrap();
        assert_ne!(e0, e1);
        assert!(e0.windows(2).any(|w| w[0] > w[1]));
        let total: usize = entries.iter().map(|e| e.len).sum();
        let resampled = epoch_order(&entries, Sampling::Resampled { q: 0.5 }, 3, 0).unwrap();
        assert_eq!(resampled.len(), total);
        assert!(resampled.iter().all(|&(e, f)| (f as usize) < entries[e as usize].len));
    }

    #[test]
    fn bad_entries_and_q_are_rejected() {
        assert!(epoch_order(&[], Sampling::Natural, 0, 0).is_err());
        let mut entries = entries(&[2]);
        let msg = epoch_order(&entries, Sampling::Resampled { q: 1.2 }, 0, 0).unwrap_err().to_string();
        assert!(msg.contains("[0, 1]"), "{msg}");
        entries[1].len = 0;
        let msg = epoch_order(&entries, Sampling::Natural, 0, 0).unwrap_err().to_string();
        assert!(msg.contains("entry 1") && msg.contains("no frames"), "{msg}");
        let huge = [DemoEntry { task: MAX_TASKS, instruction: 0, len: 1, file: 0, demo: 0, augmented: false }];
        assert!(epoch_order(&huge, Sampling::Natural, 0, 0).is_err());
    }
}
