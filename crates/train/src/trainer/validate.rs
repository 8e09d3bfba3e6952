//! The validation loss (`data.val_demos`): the mean loss and action-token accuracy of the model
//! over a fixed set of frames of the held-out demos, so `metrics.jsonl` shows over-fitting.
//!
//! The frames are chosen once ([`data::holdout::validation_frames`]: every k-th frame of the
//! held-out demos, at most `data.val_max_frames`), decoded without augmentation and scored
//! through the layer graph (`Vla::action_logits(&batch, false)`, no dropout: the reference the
//! training engine is tested against), one forward pass per batch for the loss, the accuracy and
//! the per-position breakdown. Nothing here touches the training stream, the
//! optimizer or any random generator, so a run with validation trains exactly as one without,
//! and resumed and same-seed runs log the same validation figures.
//!
//! Besides the means, the score breaks the greedy predictions down by action dimension and by
//! chunk step ([`PositionScores`]): accuracy, and the mean distance to the target in bins — a
//! near miss of one bin costs as much accuracy as a wild guess, but not as much control.
use super::checkpoint::PolicyFiles;
use super::{to_batch, EncodedInstructions};
use anyhow::Result;
use data::loader::{decode_validation, LoaderOptions};
use data::training_set::TrainingSet;
use model::ops::cross_entropy::{argmax, cross_entropy};
use model::{ActionTokenizer, Vla, ACTION_DIM};

/// Scores the model on the fixed validation frames.
pub struct Validation {
    frames: Vec<(usize, usize)>,
    batch_size: usize,
}

/// One validation pass.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ValScore {
    pub loss: f64,
    pub accuracy: f64,
    pub samples: usize,
}

/// Greedy predictions against targets, per action dimension and per chunk step.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PositionScores {
    /// Hits and summed |predicted − target| bins per action token position s = k * 7 + j.
    hits: Vec<usize>,
    bin_err: Vec<u64>,
    rows: usize,
}

impl PositionScores {
    /// Adds one batch: `pred` and `target` hold S tokens per sample, sample-major. Pure.
    pub fn add(&mut self, pred: &[u32], target: &[u32], s: usize) {
        if self.hits.len() != s {
            *self = Self { hits: vec![0; s], bin_err: vec![0; s], rows: 0 };
        }
        for (p, t) in pred.chunks_exact(s).zip(target.chunks_exact(s)) {
            for (i, (&a, &b)) in p.iter().zip(t).enumerate() {
                self.hits[i] += usize::from(a == b);
                self.bin_err[i] += u64::from(a.abs_diff(b));
            }
            self.rows += 1;
        }
    }

    /// Per group `key(position)`: the mean of `val(position)` over the group's positions and the
    /// rows added.
    fn grouped(&self, groups: usize, key: impl Fn(usize) -> usize, val: impl Fn(usize) -> f64) -> Vec<f64> {
        let mut sum = vec![0.0; groups];
        let mut n = vec![0usize; groups];
        for i in 0..self.hits.len() {
            sum[key(i)] += val(i);
            n[key(i)] += 1;
        }
        sum.iter()
            .zip(&n)
            .map(|(s, &n)| if n == 0 || self.rows == 0 { 0.0 } else { s / (n * self.rows) as f64 })
            .collect()
    }

    /// Accuracy per action dimension (7 values).
    pub fn accuracy_by_dim(&self) -> Vec<f64> {
        self.grouped(ACTION_DIM, |i| i % ACTION_DIM, |i| self.hits[i] as f64)
    }

    /// Mean |predicted − target| in bins per action dimension (7 values).
    pub fn bin_error_by_dim(&self) -> Vec<f64> {
        self.grouped(ACTION_DIM, |i| i % ACTION_DIM, |i| self.bin_err[i] as f64)
    }

    /// Accuracy per chunk step k (K values, k = 0 the action at the observed frame).
    pub fn accuracy_by_step(&self) -> Vec<f64> {
        self.grouped(self.hits.len() / ACTION_DIM, |i| i / ACTION_DIM, |i| self.hits[i] as f64)
    }

    /// Mean |predicted − target| in bins per chunk step k.
    pub fn bin_error_by_step(&self) -> Vec<f64> {
        self.grouped(self.hits.len() / ACTION_DIM, |i| i / ACTION_DIM, |i| self.bin_err[i] as f64)
    }
}

/// When validation runs: every `val_every` steps (default: every checkpoint) and at the last
/// step. Pure function.
pub fn is_val_step(step: usize, total: usize, val_every: Option<usize>, checkpoint_every: usize) -> bool {
    let every = val_every.unwrap_or(checkpoint_every).max(1);
    step.is_multiple_of(every) || step == total
}

/// Sample-weighted mean of per-batch (mean loss, mean accuracy, samples). Every sample has the
/// same number of action tokens, so this is the mean over all validation tokens. Pure function.
pub fn weighted_mean(parts: &[(f64, f64, usize)]) -> Option<ValScore> {
    let n: usize = parts.iter().map(|p| p.2).sum();
    (n > 0).then(|| {
        let w = |f: fn(&(f64, f64, usize)) -> f64| parts.iter().map(|p| f(p) * p.2 as f64).sum::<f64>() / n as f64;
        ValScore { loss: w(|p| p.0), accuracy: w(|p| p.1), samples: n }
    })
}

impl Validation {
    /// The validation of `set`, or `None` when it holds no demos out.
    pub fn new(set: &TrainingSet, max_frames: usize, batch_size: usize) -> Option<Self> {
        let lens: Vec<usize> = set.val.iter().map(|d| d.actions.len()).collect();
        let frames = data::holdout::validation_frames(&lens, max_frames);
        (!frames.is_empty()).then_some(Self { frames, batch_size: batch_size.max(1) })
    }

    pub fn frames(&self) -> usize {
        self.frames.len()
    }

    /// Mean loss and accuracy of `vla` over the validation frames, in batches of the training
    /// batch size; decoding and the forward passes run on the caller's rayon pool.
    /// Loss, accuracy and the per-position breakdown all come from the same logits
    /// (teacher-forced when autoregressive).
    pub fn score(
        &self,
        set: &TrainingSet,
        text: &EncodedInstructions,
        at: &ActionTokenizer,
        files: &PolicyFiles,
        opts: &LoaderOptions,
        vla: &Vla,
    ) -> Result<(ValScore, PositionScores)> {
        let mut parts = Vec::with_capacity(self.frames.len().div_ceil(self.batch_size));
        let mut pos = PositionScores::default();
        let cfg = &files.model_config;
        let s = cfg.action_tokens();
        for chunk in self.frames.chunks(self.batch_size) {
            let raw = decode_validation(set, chunk, opts)?;
            let batch = to_batch(&raw, text, at, cfg, files.proprio_stats.as_ref())?;
            let logits = vla.action_logits(&batch, false)?; // [B*S, 256]
            let targets = batch.action_tokens.flatten_all()?.to_vec1::<u32>()?;
            let loss = cross_entropy(&logits, &targets)?.to_scalar::<f32>()?;
            let pred: Vec<u32> = logits.to_vec2::<f32>()?.iter().map(|row| argmax(row) as u32).collect();
            let hits = pred.iter().zip(&targets).filter(|(p, t)| p == t).count();
            parts.push((f64::from(loss), hits as f64 / targets.len().max(1) as f64, raw.len()));
            pos.add(&pred, &targets, s);
        }
        let mean = weighted_mean(&parts).ok_or_else(|| anyhow::anyhow!("no validation frames"))?;
        Ok((mean, pos))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn validation_steps_default_to_checkpoints_and_include_the_last() {
        let at = |every, ck| (1..=25).filter(|&s| is_val_step(s, 25, every, ck)).collect::<Vec<_>>();
        assert_eq!(at(None, 10), [10, 20, 25]);
        assert_eq!(at(Some(5), 10), [5, 10, 15, 20, 25]);
        assert_eq!(at(Some(25), 4), [25]);
    }

    #[test]
    fn position_scores_group_by_dimension_and_step() {
        // Chunk of 2: 14 tokens per sample; two samples.
        let target: Vec<u32> = (0..28).map(|i| 100 + (i % 14) as u32).collect();
        let mut pred = target.clone();
        pred[0] = 103; // sample 0, step 0, dim 0: 3 bins off
        pred[14 + 7 + 6] = 90; // sample 1, step 1, dim 6: 23 bins off (target 113)
        let mut p = PositionScores::default();
        p.add(&pred, &target, 14);
        let acc = p.accuracy_by_dim();
        assert_eq!(acc.len(), 7);
        assert!((acc[0] - 0.75).abs() < 1e-12 && (acc[6] - 0.75).abs() < 1e-12 && acc[3] == 1.0, "{acc:?}");
        let err = p.bin_error_by_dim();
        assert!((err[0] - 0.75).abs() < 1e-12 && (err[6] - 23.0 / 4.0).abs() < 1e-12, "{err:?}");
        let by_step = p.accuracy_by_step();
        assert_eq!(by_step.len(), 2);
        assert!((by_step[0] - 13.0 / 14.0).abs() < 1e-12 && (by_step[1] - 13.0 / 14.0).abs() < 1e-12, "{by_step:?}");
        assert!((p.bin_error_by_step()[1] - 23.0 / 14.0).abs() < 1e-12);
    }

    #[test]
    fn weighted_mean_weights_batches_by_samples() {
        let s = weighted_mean(&[(1.0, 0.5, 3), (3.0, 1.0, 1)]).unwrap();
        assert_eq!((s.loss, s.accuracy, s.samples), (1.5, 0.625, 4));
        assert!(weighted_mean(&[]).is_none());
    }
}
