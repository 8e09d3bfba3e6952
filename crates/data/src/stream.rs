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

use serde::{Deserialize, Serialize};

use crate::epoch_order::EpochPlan;
pub use crate::epoch_order::{demos_per_task, epoch_order, resample_probabilities, DemoEntry, Sampling, MAX_TASKS};
use crate::error::{DataError, Result};
use crate::hash::Fnv1a;
use crate::json_io::{read_json, write_json_atomic};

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
    plan: EpochPlan,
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
        let plan = EpochPlan::new(&entries, sampling)?;
        if state.position > plan.total {
            return Err(DataError::Stream {
                reason: format!("saved position {} exceeds the epoch length {}", state.position, plan.total),
            });
        }
        let order = plan.draw(&entries, seed, state.epoch);
        Ok(SampleStream {
            entries,
            sampling,
            seed,
            fingerprint: current,
            plan,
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
            self.order = self.plan.draw(&self.entries, self.seed, self.epoch);
        }
        let (entry, frame) = self.order[self.position];
        let sample =
            Sample { entry: entry as usize, frame: frame as usize, epoch: self.epoch, position: self.position };
        self.position += 1;
        sample
    }

    /// The next `n` samples.
    pub fn next_batch(&mut self, n: usize) -> Vec<Sample> {
        (0..n).map(|_| self.next_sample()).collect()
    }

    /// Samples per epoch (= total frames of all entries).
    pub fn epoch_len(&self) -> usize {
        self.plan.total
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
    fn natural_stream_walks_whole_epochs() {
        let entries = lt_entries(&[5, 3, 2]);
        let total: usize = entries.iter().map(|e| e.len).sum();
        let mut stream = SampleStream::new(entries.clone(), Sampling::Natural, 3).unwrap();
        assert_eq!(stream.epoch_len(), total);
        for epoch in 0..3u64 {
            let expected = epoch_order(&entries, Sampling::Natural, 3, epoch).unwrap();
            for (position, &(e, f)) in expected.iter().enumerate() {
                let s = stream.next_sample();
                assert_eq!((s.entry, s.frame, s.epoch, s.position), (e as usize, f as usize, epoch, position));
            }
            assert_eq!(stream.remaining_in_epoch(), 0);
        }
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
}
