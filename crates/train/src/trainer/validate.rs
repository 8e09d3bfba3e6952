//! The validation loss (`data.val_demos`): the mean loss and action-token accuracy of the model
//! over a fixed set of frames of the held-out demos, so `metrics.jsonl` shows over-fitting.
//!
//! The frames are chosen once ([`data::holdout::validation_frames`]: every k-th frame of the
//! held-out demos, at most `data.val_max_frames`), decoded without augmentation and scored with
//! `Vla::loss(&batch, false)` (no dropout). Nothing here touches the training stream, the
//! optimizer or any random generator, so a run with validation trains exactly as one without,
//! and resumed and same-seed runs log the same validation figures.
use super::{to_batch, EncodedInstructions};
use anyhow::Result;
use data::loader::{decode_validation, LoaderOptions};
use data::training_set::TrainingSet;
use model::{ActionTokenizer, Vla, VlaConfig};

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

/// When validation runs: every `val_every` steps (default: every checkpoint) and at the last
/// step. Pure function.
pub fn is_val_step(step: usize, total: usize, val_every: Option<usize>, checkpoint_every: usize) -> bool {
    let every = val_every.unwrap_or(checkpoint_every).max(1);
    step % every == 0 || step == total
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
    pub fn score(&self, set: &TrainingSet, text: &EncodedInstructions, at: &ActionTokenizer, cfg: &VlaConfig, opts: &LoaderOptions, vla: &Vla) -> Result<ValScore> {
        let mut parts = Vec::with_capacity(self.frames.len().div_ceil(self.batch_size));
        for chunk in self.frames.chunks(self.batch_size) {
            let raw = decode_validation(set, chunk, opts)?;
            let batch = to_batch(&raw, text, at, cfg)?;
            let (loss, acc) = vla.loss(&batch, false)?;
            parts.push((f64::from(loss.to_scalar::<f32>()?), f64::from(acc.to_scalar::<f32>()?), raw.len()));
        }
        weighted_mean(&parts).ok_or_else(|| anyhow::anyhow!("no validation frames"))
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
    fn weighted_mean_weights_batches_by_samples() {
        let s = weighted_mean(&[(1.0, 0.5, 3), (3.0, 1.0, 1)]).unwrap();
        assert_eq!((s.loss, s.accuracy, s.samples), (1.5, 0.625, 4));
        assert!(weighted_mean(&[]).is_none());
    }
}
