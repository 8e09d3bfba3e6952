//! The training loop (`train --config FILE`): builds the training set and its stream (natural,
//! re-sampled or APA — paper §III-B/C, §IV), the tokenizer and action statistics, the model
//! (fresh, resumed, or fine-tuned from `init_from`), then steps AdamW over loader batches, logging
//! `metrics.jsonl` and writing atomic checkpoints. With `data.val_demos`, a validation loss over
//! held-out demos is logged on its own lines ([`validate`]). A NaN / inf loss stops the run with a
//! clear message and leaves the last good checkpoint in place; SIGINT / SIGTERM stop it after the
//! current step with a checkpoint there ([`stop`]).
//!
//! [`run`] reads as the run's stages: the checkpoint to resume, the setup (everything that can
//! fail before the run directory exists), the optimiser, the run's files; the per-step work
//! (update, metrics, validation, checkpoints) is in `steps.rs`.
pub mod checkpoint;
pub mod curves;
pub mod optim;
pub mod plot;
pub mod setup;
mod steps;
pub mod stop;
pub mod validate;

use crate::config::Config;
use crate::rundir::{resolve_checkpoint, write_atomic, Metrics};
use anyhow::{bail, Context, Result};
use checkpoint::{write_policy_files, TrainState};
use data::loader::RawBatch;
use model::{ActionTokenizer, Batch};
use optim::{AdamW, AdamWParams};
use std::path::{Path, PathBuf};
use steps::Trainer;

/// What a finished run reports.
#[derive(Debug, Clone)]
pub struct RunSummary {
    pub out: PathBuf,
    pub steps: usize,
    pub last_loss: f64,
    pub last_checkpoint: PathBuf,
    pub samples_per_s: f64,
    /// `--resume` of a run that had already reached its last step: nothing was trained.
    pub already_complete: bool,
}

/// Encoded instructions, one per `TrainingSet::instructions` entry.
pub struct EncodedInstructions {
    pub ids: Vec<Vec<u32>>,
    pub lens: Vec<usize>,
}

/// RawBatch → model Batch: agentview (and, with `use_wrist`, wrist) frames as f32 tensors, the
/// text ids right-padded to the batch's longest instruction, proprio with `use_proprio`
/// (standardised by `proprio` when the run has statistics, as `vla eval` does), and the action
/// chunks as tokens u32 [B, K*7] (column k*7 + j = dim j of the chunk's k-th action).
pub fn to_batch(
    raw: &RawBatch,
    text: &EncodedInstructions,
    at: &ActionTokenizer,
    cfg: &model::VlaConfig,
    proprio: Option<&model::ProprioStats>,
) -> Result<Batch> {
    let n = raw.len();
    let s = raw.image_size;
    let dev = &candle_core::Device::Cpu;
    let frames: Vec<&[u8]> = raw.images.chunks_exact(s * s * 3).collect();
    let images = model::hwc_u8_to_tensor(&frames, s, s)?;
    let wrist = if cfg.use_wrist {
        let w = raw.wrist.as_ref().context("the model uses the wrist camera but the loader decoded no wrist frames")?;
        let frames: Vec<&[u8]> = w.chunks_exact(s * s * 3).collect();
        Some(model::hwc_u8_to_tensor(&frames, s, s)?)
    } else {
        None
    };
    let width = raw.instructions.iter().map(|&i| text.lens[i]).max().unwrap_or(1).max(1);
    let mut ids = Vec::with_capacity(n * width);
    let mut lens = Vec::with_capacity(n);
    for &i in &raw.instructions {
        ids.extend_from_slice(&text.ids[i][..width]);
        lens.push(text.lens[i]);
    }
    let text_ids = candle_core::Tensor::from_vec(ids, (n, width), dev)?;
    let k = cfg.chunk;
    if let Some(c) = raw.actions.iter().find(|c| c.len() != k) {
        bail!("a sample carries {} actions but the model predicts chunks of {k} (model.chunk)", c.len());
    }
    let tokens: Vec<u32> = raw.actions.iter().flatten().flat_map(|a| at.encode(a)).collect();
    let action_tokens = candle_core::Tensor::from_vec(tokens, (n, k * model::ACTION_DIM), dev)?;
    let proprio = if cfg.use_proprio {
        let flat: Vec<f32> = match proprio {
            Some(st) => raw.proprio.iter().flat_map(|p| st.normalized(*p)).collect(),
            None => raw.proprio.iter().flatten().copied().collect(),
        };
        Some(candle_core::Tensor::from_vec(flat, (n, model::PROPRIO_DIM), dev)?)
    } else {
        None
    };
    Ok(Batch { images, wrist, proprio, text_ids, text_len: lens, action_tokens })
}

/// Runs (or resumes) the experiment described by `cfg`.
pub fn run(cfg: &Config, resume: bool) -> Result<RunSummary> {
    let threads = model::configure_threads(None, Some(1));
    let out = cfg.train.out.clone();
    let prev = previous_checkpoint(&out, resume)?;
    // Everything that can be wrong with the config or the data fails here, before the run
    // directory exists.
    let s = setup::prepare(cfg, prev.as_deref())?;
    let _lock = crate::outputs::claim(&out, crate::outputs::Kind::Run, "train.out")?;
    let (opt, step) = optimizer(cfg, &s.varmap, prev.as_deref())?;
    if let Some(ck) = prev.as_deref().filter(|_| step >= s.total_steps) {
        return nothing_to_train(&out, ck, step, s.total_steps);
    }
    write_run_files(cfg, &s, &out)?;
    let metrics = Metrics::open(&out.join("metrics.jsonl"), prev.as_ref().map(|_| step))?;
    let stop = stop::StopRequest::install().context("installing the SIGINT / SIGTERM handlers")?;
    let mut t = Trainer::start(cfg, s, opt, metrics, step, prev.unwrap_or_default())?;
    while t.step < t.total {
        t.train_step()?;
        if stop.requested() && t.step < t.total {
            let ck = t.checkpoint_for_stop()?;
            bail!(
                "stopped by a signal after step {} of {}: checkpoint {} written; continue with --resume",
                t.step,
                t.total,
                ck.display()
            );
        }
    }
    Ok(t.finish(threads))
}

/// `--resume` of a run at or past the steps the config now asks for: a finished run is
/// reported as such (with its last loss, not a loss of no step), a shorter `train.steps` refused.
fn nothing_to_train(out: &Path, ck: &Path, step: usize, total: usize) -> Result<RunSummary> {
    if step > total {
        bail!(
            "--resume: {} has already trained {step} steps ({}), more than the {total} that train.steps / train.epochs now give; nothing to train (raise train.steps above {step} to continue)",
            out.display(),
            ck.display()
        );
    }
    let st: TrainState = checkpoint::read_json(&ck.join("state.json"))?;
    Ok(RunSummary {
        out: out.to_path_buf(),
        steps: step,
        last_loss: st.last_loss,
        last_checkpoint: ck.to_path_buf(),
        samples_per_s: 0.0,
        already_complete: true,
    })
}

/// The checkpoint `--resume` continues from; without `--resume`, refuses a directory that
/// already holds a run.
fn previous_checkpoint(out: &Path, resume: bool) -> Result<Option<PathBuf>> {
    if resume {
        let ck = resolve_checkpoint(out).with_context(|| format!("--resume: no checkpoint in {}", out.display()))?;
        return Ok(Some(ck));
    }
    if out.join("last").exists() {
        bail!("{} already holds a run (it has a `last` checkpoint); pass --resume to continue it, or choose another train.out", out.display());
    }
    Ok(None)
}

/// AdamW over every variable, with its moments and step count restored from `prev`; returns
/// the optimiser and the step the run starts at.
fn optimizer(cfg: &Config, varmap: &candle_nn::VarMap, prev: Option<&Path>) -> Result<(AdamW, usize)> {
    let mut opt = AdamW::new(
        varmap
            .data()
            .lock()
            .map_err(|_| anyhow::anyhow!("var map poisoned"))?
            .iter()
            .map(|(k, v)| (k.clone(), v.clone()))
            .collect(),
        AdamWParams {
            beta1: cfg.optim.beta1,
            beta2: cfg.optim.beta2,
            eps: cfg.optim.eps,
            weight_decay: cfg.optim.weight_decay,
        },
    )?;
    let mut step = 0usize;
    if let Some(ck) = prev {
        let st: TrainState = checkpoint::read_json(&ck.join("state.json"))?;
        opt.load(&ck.join("optimizer.safetensors"), st.optimizer_t)?;
        step = st.step;
        tracing::info!("resuming {} at step {step}", cfg.train.out.display());
    }
    Ok((opt, step))
}

/// The run's own files: its config, the policy files, the dataset spec and the normalisation
/// statistics.
fn write_run_files(cfg: &Config, s: &setup::Setup, out: &Path) -> Result<()> {
    write_atomic(&out.join("config.toml"), toml::to_string_pretty(cfg)?.as_bytes())?;
    write_policy_files(out, &s.files)?;
    s.set.spec.save(&out.join("dataset_spec.json"))?;
    s.norm_stats.save(&out.join("norm_stats.json"))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use data::stream::StreamState;

    fn raw(chunk: usize, wrist: bool) -> RawBatch {
        let s = 8;
        let actions: Vec<Vec<[f32; 7]>> = (0..2)
            .map(|b| {
                (0..chunk)
                    .map(|k| std::array::from_fn(|j| (b as f32 - 0.5) * 0.4 + k as f32 * 0.1 - j as f32 * 0.05))
                    .collect()
            })
            .collect();
        RawBatch {
            image_size: s,
            images: (0..2 * s * s * 3).map(|i| (i % 200) as u8).collect(),
            wrist: wrist.then(|| (0..2 * s * s * 3).map(|i| 255 - (i % 200) as u8).collect()),
            proprio: vec![[0.5; 8]; 2],
            actions,
            instructions: vec![0, 0],
            tasks: vec![0, 0],
            state_after: StreamState { epoch: 0, position: 2, fingerprint: 0 },
        }
    }

    #[test]
    fn to_batch_lays_out_chunks_and_passes_the_wrist_frames() {
        let text = EncodedInstructions { ids: vec![vec![3, 4, 0]], lens: vec![2] };
        let at = ActionTokenizer::new(model::ActionStats { q01: [-1.0; 7], q99: [1.0; 7] }).unwrap();
        let cfg = model::VlaConfig {
            image_size: 8,
            chunk: 3,
            use_wrist: true,
            use_proprio: true,
            ..model::VlaConfig::tiny()
        };
        let r = raw(3, true);
        let b = to_batch(&r, &text, &at, &cfg, None).unwrap();
        assert_eq!(b.action_tokens.dims(), &[2, 3 * model::ACTION_DIM]);
        let tokens = b.action_tokens.to_vec2::<u32>().unwrap();
        for (row, chunk) in tokens.iter().zip(&r.actions) {
            for (k, a) in chunk.iter().enumerate() {
                assert_eq!(&row[k * 7..k * 7 + 7], &at.encode(a)[..], "action {k}");
            }
        }
        let w = b.wrist.as_ref().expect("wrist tensor");
        assert_eq!(w.dims(), b.images.dims());
        let frames: Vec<&[u8]> = r.wrist.as_ref().unwrap().chunks_exact(8 * 8 * 3).collect();
        let want = model::hwc_u8_to_tensor(&frames, 8, 8).unwrap();
        assert_eq!(
            w.flatten_all().unwrap().to_vec1::<f32>().unwrap(),
            want.flatten_all().unwrap().to_vec1::<f32>().unwrap()
        );
        assert_eq!(b.proprio.as_ref().map(|p| p.dims().to_vec()), Some(vec![2, model::PROPRIO_DIM]));
        // With statistics the proprio rows are standardised, row by row, exactly as
        // `ProprioStats::normalized` (what `vla eval` applies to an observation).
        let st = model::ProprioStats { mean: [0.5; model::PROPRIO_DIM], std: [2.0; model::PROPRIO_DIM] };
        let bn = to_batch(&r, &text, &at, &cfg, Some(&st)).unwrap();
        let got = bn.proprio.as_ref().unwrap().to_vec2::<f32>().unwrap();
        for (row, p) in got.iter().zip(&r.proprio) {
            assert_eq!(row[..], st.normalized(*p)[..]);
        }
        assert_ne!(got, b.proprio.as_ref().unwrap().to_vec2::<f32>().unwrap());
        // Without use_wrist the frames are not passed; K = 1 gives [B, 7] as before chunks.
        let one = model::VlaConfig { chunk: 1, use_wrist: false, ..cfg.clone() };
        let b1 = to_batch(&raw(1, true), &text, &at, &one, None).unwrap();
        assert!(b1.wrist.is_none());
        assert_eq!(b1.action_tokens.dims(), &[2, 7]);
        // Mismatches are errors, not silent shape bugs.
        assert!(to_batch(&raw(2, true), &text, &at, &cfg, None).unwrap_err().to_string().contains("model.chunk"));
        assert!(to_batch(&raw(3, false), &text, &at, &cfg, None).unwrap_err().to_string().contains("wrist"));
    }
}
