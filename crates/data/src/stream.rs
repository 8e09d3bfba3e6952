//! Sampling streams over (demo entry, frame) pairs: the order in which training visits
//! frames, deterministic from (seed, epoch) and resumable from a saved (epoch, position).
//!
//! - Natural: every frame of every entry exactly once per epoch, shuffled (the baseline).
//! - Re-sampled (paper §III-C, Eq. 2, after Kang et al.): each sample picks task j with
//!   p_j = n_j^q / Σ_i n_i^q, n_j = number of demo ENTRIES of task j, then one of its demos
//!   uniformly, then a frame of that demo uniformly. An epoch has as many samples as the
//!   natural epoch over the same entries.
//! - APA (paper §IV, Step 3): the natural stream over the original entries plus the
//!   augmented ones; augmented demos are simply more entries (own instruction id, flag set).
//!
//! Each epoch's order is materialized from a ChaCha8 generator seeded with `seed` on
//! stream `epoch`, so resuming regenerates the epoch and skips to `position`. A saved
//! [`StreamState`] carries a fingerprint of (entries, sampling, seed) and is refused by a
//! stream built differently.

use std::path::Path;

use rand::distr::{weighted::WeightedIndex, Distribution};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::error::{DataError, Result};
use crate::hash::Fnv1a;
use crate::json_io::{read_json, write_json_atomic};

/// One demonstration the stream can draw frames from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct DemoEntry {
    /// Task index (into the caller's task list); Eq. 2 counts entries per task.
    pub task: usize,
    /// Instruction id (into the caller's instruction table; augmented demos have their own).
    pub instruction: usize,
    /// Number of frames.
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

/// Where a stream is: the next sample is `position` of `epoch`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct StreamState {
    pub epoch: u64,
    pub position: usize,
    /// Fingerprint of (entries, sampling, seed) of the stream that wrote this state.
    pub fingerprint: u64,
}

impl StreamState {
    pub fn save(&self, path: &Path) -> Result<()> {
        write_json_atomic(path, self)
    }

    pub fn load(path: &Path) -> Result<StreamState> {
        read_json(path)
    }
}

/// One drawn sample: frame `frame` of entry `entry`, drawn at `position` of `epoch`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Sample {
    pub entry: usize,
    pub frame: usize,
    pub epoch: u64,
    pub position: usize,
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

/// What an epoch is drawn from, checked once.
#[derive(Debug, Clone)]
enum Plan {
    Natural,
    Resampled { pick_task: WeightedIndex<f64>, by_task: Vec<Vec<u32>> },
}

fn plan(entries: &[DemoEntry], sampling: Sampling) -> Result<(Plan, usize)> {
    let total = validate(entries, sampling)?;
    let plan = match sampling {
        Sampling::Natural => Plan::Natural,
        Sampling::Resampled { q } => {
            let p = resample_probabilities(&entries.iter().fold(vec![0usize; demos_per_task(entries).len()], |mut c, e| { c[e.task] += e.len; c }), q)?;
            let pick_task = WeightedIndex::new(&p).map_err(|e| DataError::Stream { reason: e.to_string() })?;
            let mut by_task: Vec<Vec<u32>> = vec![Vec::new(); p.len()];
            for (i, e) in entries.iter().enumerate() {
                for _ in 0..e.len { by_task[e.task].push(i as u32); }
            }
            Plan::Resampled { pick_task, by_task }
        }
    };
    Ok((plan, total))
}

fn draw_order(entries: &[DemoEntry], plan: &Plan, total: usize, seed: u64, epoch: u64) -> Vec<(u32, u32)> {
    let mut rng = epoch_rng(seed, epoch);
    match plan {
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

/// The full sample order of one epoch as (entry, frame) pairs: a pure function of its
/// arguments (what [`SampleStream`] replays).
pub fn epoch_order(entries: &[DemoEntry], sampling: Sampling, seed: u64, epoch: u64) -> Result<Vec<(u32, u32)>> {
    let (plan, total) = plan(entries, sampling)?;
    Ok(draw_order(entries, &plan, total, seed, epoch))
}

fn fingerprint(entries: &[DemoEntry], sampling: Sampling, seed: u64) -> u64 {
    let mut h = Fnv1a::default();
    h.u64(seed).u64(entries.len() as u64);
    for e in entries {
        h.u64(e.task as u64).u64(e.instruction as u64).u64(e.len as u64);
        h.u64(e.file as u64).u64(e.demo as u64).u64(u64::from(e.augmented));
    }
    match sampling {
        Sampling::Natural => h.str("natural"),
        Sampling::Resampled { q } => h.str("resampled").u64(q.to_bits()),
    };
    h.finish()
}

/// An endless, resumable stream of samples; epochs follow each other.
#[derive(Debug, Clone)]
pub struct SampleStream {
    entries: Vec<DemoEntry>,
    sampling: Sampling,
    seed: u64,
    fingerprint: u64,
    plan: Plan,
    total: usize,
    epoch: u64,
    position: usize,
    order: Vec<(u32, u32)>,
}

impl SampleStream {
    /// A stream starting at epoch 0, position 0.
    pub fn new(entries: Vec<DemoEntry>, sampling: Sampling, seed: u64) -> Result<Self> {
        let fingerprint = fingerprint(&entries, sampling, seed);
        SampleStream::resume(entries, sampling, seed, StreamState { epoch: 0, position: 0, fingerprint })
    }

    /// The APA stream: natural order over originals (flag unset) plus augmented demos
    /// (flag set); entries are the originals followed by the augmented ones.
    pub fn apa(originals: Vec<DemoEntry>, augmented: Vec<DemoEntry>, seed: u64) -> Result<Self> {
        if let Some(i) = originals.iter().position(|e| e.augmented) {
            return Err(DataError::Stream { reason: format!("original entry {i} has the augmented flag set") });
        }
        if let Some(i) = augmented.iter().position(|e| !e.augmented) {
            return Err(DataError::Stream { reason: format!("augmented entry {i} has the augmented flag unset") });
        }
        let mut entries = originals;
        entries.extend(augmented);
        SampleStream::new(entries, Sampling::Natural, seed)
    }

    /// A stream continuing exactly where `state` was taken; the entries, sampling and seed
    /// must be those of the stream that produced it.
    pub fn resume(entries: Vec<DemoEntry>, sampling: Sampling, seed: u64, state: StreamState) -> Result<Self> {
        let current = fingerprint(&entries, sampling, seed);
        if state.fingerprint != current {
            return Err(DataError::ResumeMismatch { saved: state.fingerprint, current });
        }
        let (plan, total) = plan(&entries, sampling)?;
        if state.position > total {
            return Err(DataError::Stream {
                reason: format!("saved position {} exceeds the epoch length {total}", state.position),
            });
        }
        let order = draw_order(&entries, &plan, total, seed, state.epoch);
        Ok(SampleStream {
            entries,
            sampling,
            seed,
            fingerprint: current,
            plan,
            total,
            epoch: state.epoch,
            position: state.position,
            order,
        })
    }

    /// The state to save; [`SampleStream::resume`] with it yields the same next samples.
    pub fn state(&self) -> StreamState {
        StreamState { epoch: self.epoch, position: self.position, fingerprint: self.fingerprint }
    }

    /// Draw the next sample, moving to the next epoch when the current one is exhausted.
    pub fn next_sample(&mut self) -> Sample {
        if self.position == self.order.len() {
            self.epoch += 1;
            self.position = 0;
            self.order = draw_order(&self.entries, &self.plan, self.total, self.seed, self.epoch);
        }
        let (entry, frame) = self.order[self.position];
        let sample = Sample { entry: entry as usize, frame: frame as usize, epoch: self.epoch, position: self.position };
        self.position += 1;
        sample
    }

    /// The next `n` samples.
    pub fn next_batch(&mut self, n: usize) -> Vec<Sample> {
        (0..n).map(|_| self.next_sample()).collect()
    }

    /// Samples per epoch (= total frames of all entries).
    pub fn epoch_len(&self) -> usize {
        self.total
    }

    /// Samples left before the current epoch ends.
    pub fn remaining_in_epoch(&self) -> usize {
        self.order.len() - self.position
    }

    pub fn entries(&self) -> &[DemoEntry] {
        &self.entries
    }

    pub fn sampling(&self) -> Sampling {
        self.sampling
    }

    /// Eq. 2 task probabilities of a re-sampled stream (None for natural order).
    pub fn task_probabilities(&self) -> Option<Vec<f64>> {
        match self.sampling {
            Sampling::Natural => None,
            Sampling::Resampled { q } => resample_probabilities(&demos_per_task(&self.entries), q).ok(),
        }
    }
}

impl Iterator for SampleStream {
    type Item = Sample;

    fn next(&mut self) -> Option<Sample> {
        Some(self.next_sample())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Demo entries with LT-like counts per task and varied lengths.
    fn lt_entries(counts: &[usize]) -> Vec<DemoEntry> {
        let mut out = Vec::new();
        for (task, &n) in counts.iter().enumerate() {
            for d in 0..n {
                // Lengths differ across tasks and demos, so frame-weighted sampling would show.
                let len = 20 + 13 * task + (d * 7) % 11;
                out.push(DemoEntry { task, instruction: task, len, file: task, demo: d, augmented: false });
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
        let entries = lt_entries(&[5, 3, 2]);
        let total: usize = entries.iter().map(|e| e.len).sum();
        let mut stream = SampleStream::new(entries.clone(), Sampling::Natural, 3).unwrap();
        assert_eq!(stream.epoch_len(), total);
        for epoch in 0..3u64 {
            let mut seen: Vec<Vec<u32>> = entries.iter().map(|e| vec![0; e.len]).collect();
            for _ in 0..total {
                let s = stream.next_sample();
                assert_eq!(s.epoch, epoch);
                seen[s.entry][s.frame] += 1;
            }
            assert!(seen.iter().flatten().all(|&c| c == 1), "epoch {epoch}: a frame missed or repeated");
        }
        // Epochs are shuffled differently, and not left in index order.
        let e0 = epoch_order(&entries, Sampling::Natural, 3, 0).unwrap();
        let e1 = epoch_order(&entries, Sampling::Natural, 3, 1).unwrap();
        assert_ne!(e0, e1);
        assert!(e0.windows(2).any(|w| w[0] > w[1]));
    }

    #[test]
    fn resampled_task_frequencies_match_eq_2() {
        let counts = [46, 28, 19, 15, 11, 9, 8, 7, 6, 5];
        let entries = lt_entries(&counts);
        let q = 0.5;
        let p = resample_probabilities(&counts, q).unwrap();
        let mut stream = SampleStream::new(entries.clone(), Sampling::Resampled { q }, 11).unwrap();
        assert_eq!(stream.task_probabilities().unwrap(), p);
        let n = 200_000;
        let mut hits = vec![0usize; counts.len()];
        let mut demo_hits = vec![0usize; entries.len()];
        for s in stream.by_ref().take(n) {
            let e = entries[s.entry];
            assert!(s.frame < e.len);
            hits[e.task] += 1;
            demo_hits[s.entry] += 1;
        }
        let mut chi2 = 0.0;
        let mut max_dev: f64 = 0.0;
        for (j, &h) in hits.iter().enumerate() {
            let expected = p[j] * n as f64;
            chi2 += (h as f64 - expected).powi(2) / expected;
            max_dev = max_dev.max((h as f64 / n as f64 - p[j]).abs());
        }
        // 9 degrees of freedom: the 0.999 quantile is 27.88; sd of a frequency <= 0.0011.
        assert!(chi2 < 27.88, "chi-square {chi2:.2} (hits {hits:?})");
        assert!(max_dev < 0.005, "max abs deviation {max_dev:.4}");
        // Within task 0 the demos are drawn uniformly (expected p_0 n / 46 each).
        let expected = p[0] * n as f64 / 46.0;
        for &h in &demo_hits[..46] {
            assert!((h as f64 - expected).abs() < 5.0 * expected.sqrt(), "demo hits {h} vs {expected:.0}");
        }
    }

    #[test]
    fn q_one_and_q_zero_limits() {
        let entries = lt_entries(&[40, 10]);
        let total: usize = entries.iter().map(|e| e.len).sum();
        let s = SampleStream::new(entries.clone(), Sampling::Resampled { q: 0.0 }, 0).unwrap();
        assert_eq!(s.task_probabilities().unwrap(), [0.5, 0.5]);
        assert_eq!(s.epoch_len(), total);
        let s = SampleStream::new(entries, Sampling::Resampled { q: 1.0 }, 0).unwrap();
        assert_eq!(s.task_probabilities().unwrap(), [0.8, 0.2]);
    }

    #[test]
    fn bad_entries_and_q_are_rejected() {
        assert!(SampleStream::new(vec![], Sampling::Natural, 0).is_err());
        let mut entries = lt_entries(&[2]);
        assert!(SampleStream::new(entries.clone(), Sampling::Resampled { q: 1.2 }, 0)
            .unwrap_err()
            .to_string()
            .contains("[0, 1]"));
        entries[1].len = 0;
        let msg = SampleStream::new(entries, Sampling::Natural, 0).unwrap_err().to_string();
        assert!(msg.contains("entry 1") && msg.contains("no frames"), "{msg}");
        let huge = vec![DemoEntry { task: MAX_TASKS, instruction: 0, len: 1, file: 0, demo: 0, augmented: false }];
        assert!(SampleStream::new(huge, Sampling::Natural, 0).is_err());
    }
}
