//! The training loop (`train --config FILE`): builds the training set and its stream (natural,
//! re-sampled or APA — paper §III-B/C, §IV), the tokenizer and action statistics, the model
//! (fresh, resumed, or fine-tuned from `init_from`), then steps AdamW over loader batches, logging
//! `metrics.jsonl` and writing atomic checkpoints. A NaN / inf loss stops the run with a clear
//! message and leaves the last good checkpoint in place.
pub mod checkpoint;
pub mod optim;
pub mod setup;

use crate::config::Config;
use crate::rundir::{ckpt_name, publish_checkpoint, resolve_checkpoint, write_atomic, Metrics};
use crate::schedule::lr_at;
use anyhow::{bail, Context, Result};
use checkpoint::{write_policy_files, PolicyFiles, TrainState};
use data::loader::{Loader, RawBatch};
use indicatif::{ProgressBar, ProgressStyle};
use model::{ActionTokenizer, Batch, Vla};
use optim::{AdamW, AdamWParams};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// What a finished run reports.
#[derive(Debug, Clone)]
pub struct RunSummary {
    pub out: PathBuf,
    pub steps: usize,
    pub last_loss: f64,
    pub last_checkpoint: PathBuf,
    pub samples_per_s: f64,
}

/// Encoded instructions, one per `TrainingSet::instructions` entry.
pub struct EncodedInstructions {
    pub ids: Vec<Vec<u32>>,
    pub lens: Vec<usize>,
}

/// RawBatch → model Batch.
pub fn to_batch(raw: &RawBatch, text: &EncodedInstructions, at: &ActionTokenizer, cfg: &model::VlaConfig) -> Result<Batch> {
    let n = raw.len();
    let s = raw.image_size;
    let frames: Vec<&[u8]> = raw.images.chunks_exact(s * s * 3).collect();
    let images = model::hwc_u8_to_tensor(&frames, s, s)?;
    let width = raw.instructions.iter().map(|&i| text.lens[i]).max().unwrap_or(1).max(1);
    let mut ids = Vec::with_capacity(n * width);
    let mut lens = Vec::with_capacity(n);
    for &i in &raw.instructions {
        ids.extend_from_slice(&text.ids[i][..width]);
        lens.push(text.lens[i]);
    }
    let text_ids = candle_core::Tensor::from_vec(ids, (n, width), &candle_core::Device::Cpu)?;
    let tokens: Vec<u32> = raw.actions.iter().flat_map(|a| at.encode(a)).collect();
    let action_tokens = candle_core::Tensor::from_vec(tokens, (n, 7), &candle_core::Device::Cpu)?;
    let proprio = if cfg.use_proprio {
        let flat: Vec<f32> = raw.proprio.iter().flatten().copied().collect();
        Some(candle_core::Tensor::from_vec(flat, (n, 8), &candle_core::Device::Cpu)?)
    } else {
        None
    };
    Ok(Batch { images, wrist: None, proprio, text_ids, text_len: lens, action_tokens })
}

fn save_checkpoint(run: &Path, step: usize, varmap: &candle_nn::VarMap, opt: &AdamW, state: &TrainState, files: &PolicyFiles) -> Result<PathBuf> {
    let tmp = run.join(format!(".{}.tmp", ckpt_name(step)));
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).ok();
    }
    std::fs::create_dir_all(&tmp).with_context(|| format!("creating {}", tmp.display()))?;
    model::save_weights(varmap, &tmp.join("model.safetensors"))?;
    opt.save(&tmp.join("optimizer.safetensors"))?;
    crate::rundir::write_json(&tmp.join("state.json"), state)?;
    write_policy_files(&tmp, files)?;
    publish_checkpoint(run, &tmp, step, 3)
}

/// Runs (or resumes) the experiment described by `cfg`.
pub fn run(cfg: &Config, resume: bool) -> Result<RunSummary> {
    let threads = model::configure_threads(None, Some(1));
    let out = cfg.train.out.clone();
    let prev = if resume {
        let ck = resolve_checkpoint(&out).with_context(|| format!("--resume: no checkpoint in {}", out.display()))?;
        Some(ck)
    } else {
        if out.join("last").exists() {
            bail!("{} already holds a run (it has a `last` checkpoint); pass --resume to continue it, or choose another train.out", out.display());
        }
        None
    };
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let s = setup::prepare(cfg, prev.as_deref())?;
    let mut opt = AdamW::new(
        s.varmap.data().lock().map_err(|_| anyhow::anyhow!("var map poisoned"))?.iter().map(|(k, v)| (k.clone(), v.clone())).collect(),
        AdamWParams { beta1: cfg.optim.beta1, beta2: cfg.optim.beta2, eps: cfg.optim.eps, weight_decay: cfg.optim.weight_decay },
    )?;
    let mut step = 0usize;
    if let Some(ck) = &prev {
        let st: TrainState = checkpoint::read_json(&ck.join("state.json"))?;
        opt.load(&ck.join("optimizer.safetensors"), st.optimizer_t)?;
        step = st.step;
        tracing::info!("resuming {} at step {step}", out.display());
    }
    write_atomic(&out.join("config.toml"), toml::to_string_pretty(cfg)?.as_bytes())?;
    write_policy_files(&out, &s.files)?;
    s.set.spec.save(&out.join("dataset_spec.json"))?;
    s.norm_stats.save(&out.join("norm_stats.json"))?;
    let mut metrics = Metrics::open(&out.join("metrics.jsonl"), prev.as_ref().map(|_| step))?;

    let total = s.total_steps;
    let loader = Loader::start(s.set.clone(), s.stream, cfg.train.batch_size, s.files.model_config.image_size, cfg.data.prefetch, cfg.data.loader_threads)?;
    let at = ActionTokenizer::new(s.files.action_stats.clone())?;
    let bar = ProgressBar::new(total as u64).with_position(step as u64);
    bar.set_style(ProgressStyle::with_template("{bar:40} {pos}/{len} steps {elapsed_precise} eta {eta} {msg}")?);
    let started = Instant::now();
    let (mut window_t, mut window_n) = (Instant::now(), 0usize);
    let mut last_loss = f64::NAN;
    let mut sps = 0.0;
    let mut last_ckpt = prev.clone().unwrap_or_default();
    let mut last_stream = None;
    while step < total {
        let raw = loader.next_batch()?;
        let batch = to_batch(&raw, &s.text, &at, &s.files.model_config)?;
        let lr = lr_at(&cfg.optim, step, total);
        let vla: &Vla = &s.model;
        let (loss, acc, gnorm) = model::in_pool(|| -> Result<(f64, f64, f64)> {
            let (loss, acc) = vla.loss(&batch, true)?;
            let lv = f64::from(loss.to_scalar::<f32>()?);
            if !lv.is_finite() {
                return Ok((lv, 0.0, 0.0));
            }
            let grads = loss.backward()?;
            let gnorm = opt.grad_norm(&grads)?;
            let clip = cfg.optim.grad_clip;
            let scale = if clip > 0.0 && gnorm > clip { clip / (gnorm + 1e-6) } else { 1.0 };
            opt.step(&grads, lr, scale)?;
            Ok((lv, f64::from(acc.to_scalar::<f32>()?), gnorm))
        })?;
        if !loss.is_finite() {
            bar.abandon();
            bail!(
                "loss became {loss} at step {} (lr {lr:.3e}); the run stopped without saving. The last good checkpoint is {} — lower optim.lr or check the data",
                step + 1,
                if last_ckpt.as_os_str().is_empty() { "none (no checkpoint written yet)".to_string() } else { last_ckpt.display().to_string() }
            );
        }
        step += 1;
        last_loss = loss;
        last_stream = Some(raw.state_after);
        window_n += raw.len();
        bar.inc(1);
        if step % cfg.train.log_every == 0 || step == total {
            sps = window_n as f64 / window_t.elapsed().as_secs_f64().max(1e-9);
            (window_t, window_n) = (Instant::now(), 0);
            bar.set_message(format!("loss {loss:.4} acc {acc:.3} {sps:.0} samples/s"));
            metrics.log(&serde_json::json!({
                "step": step, "loss": loss, "action_token_accuracy": acc, "lr": lr, "grad_norm": gnorm,
                "samples_per_s": sps, "epoch": raw.state_after.epoch, "elapsed_s": started.elapsed().as_secs_f64(),
            }))?;
        }
        if step % cfg.train.checkpoint_every == 0 || step == total {
            let state = TrainState { step, total_steps: total, optimizer_t: opt.t, stream: raw.state_after, last_loss: loss };
            last_ckpt = save_checkpoint(&out, step, &s.varmap, &opt, &state, &s.files)?;
        }
    }
    bar.finish();
    let _ = last_stream;
    tracing::info!("trained {} to step {step} ({threads} threads); last checkpoint {}", out.display(), last_ckpt.display());
    Ok(RunSummary { out, steps: step, last_loss, last_checkpoint: last_ckpt, samples_per_s: sps })
}
