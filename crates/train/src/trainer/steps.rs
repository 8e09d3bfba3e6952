//! The steps of a training run once its directory and optimiser are ready: each step draws a
//! loader batch, takes one AdamW update (clipped by `optim.grad_clip`), and then, on their own
//! schedules, logs `metrics.jsonl`, scores the held-out demos ([`super::validate`]) and writes an
//! atomic checkpoint. Kept apart from [`super::run`], which resolves the run (fresh or resumed)
//! and writes its files, so that the loop reads as the sequence of a step's parts.
use super::checkpoint::{write_policy_files, PolicyFiles, TrainState};
use super::optim::AdamW;
use super::setup::Setup;
use super::stop::obsolete_stop_checkpoints;
use super::validate::{self, Validation};
use super::{to_batch, EncodedInstructions, RunSummary};
use crate::config::Config;
use crate::rundir::{ckpt_name, publish_checkpoint, Metrics};
use crate::schedule::lr_at;
use anyhow::{bail, Context, Result};
use data::loader::{Loader, LoaderOptions, RawBatch};
use data::stream::StreamState;
use data::training_set::TrainingSet;
use indicatif::{ProgressBar, ProgressStyle};
use model::{ActionTokenizer, Vla};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

/// A running training loop: the model and data it steps over, and its progress.
pub(super) struct Trainer<'a> {
    cfg: &'a Config,
    out: PathBuf,
    set: Arc<TrainingSet>,
    text: EncodedInstructions,
    files: PolicyFiles,
    varmap: candle_nn::VarMap,
    model: Vla,
    opt: AdamW,
    metrics: Metrics,
    loader: Loader,
    loader_opts: LoaderOptions,
    at: ActionTokenizer,
    validation: Option<Validation>,
    bar: ProgressBar,
    /// The bar as log lines (every 20 metrics lines), for runs whose stderr is a file.
    progress: crate::progress::Progress,
    started: Instant,
    /// Start and samples of the current samples/s window (validation time left out).
    window: (Instant, usize),
    pub step: usize,
    pub total: usize,
    last_loss: f64,
    /// The stream position after the last step's batch (what a stop's checkpoint records).
    last_stream: Option<StreamState>,
    samples_per_s: f64,
    last_ckpt: PathBuf,
}

/// Loss, action-token accuracy, gradient norm and learning rate of one update.
struct Update {
    loss: f64,
    acc: f64,
    grad_norm: f64,
    lr: f64,
}

impl<'a> Trainer<'a> {
    /// Starts the loader and the progress bar at `step` (0, or the resumed checkpoint's step,
    /// `last_ckpt`).
    pub fn start(
        cfg: &'a Config,
        s: Setup,
        opt: AdamW,
        metrics: Metrics,
        step: usize,
        last_ckpt: PathBuf,
    ) -> Result<Self> {
        let Setup { set, stream, text, files, varmap, model, total_steps, .. } = s;
        let loader_opts = super::setup::loader_options(cfg, &files.model_config);
        let validation = Validation::new(&set, cfg.data.val_max_frames, cfg.train.batch_size);
        if let Some(v) = &validation {
            tracing::info!("validation loss over {} frames of the held-out demos", v.frames());
        }
        let loader = Loader::start(set.clone(), stream, loader_opts)?;
        let at = ActionTokenizer::new(files.action_stats.clone())?;
        let bar = ProgressBar::new(total_steps as u64).with_position(step as u64);
        bar.set_style(ProgressStyle::with_template("{bar:40} {pos}/{len} steps {elapsed_precise} eta {eta} {msg}")?);
        let progress = crate::progress::Progress::new("train", "steps", step, total_steps, cfg.train.log_every * 20);
        Ok(Self {
            cfg,
            out: cfg.train.out.clone(),
            set,
            text,
            files,
            varmap,
            model,
            opt,
            metrics,
            loader,
            loader_opts,
            at,
            validation,
            bar,
            progress,
            started: Instant::now(),
            window: (Instant::now(), 0),
            step,
            total: total_steps,
            last_loss: f64::NAN,
            last_stream: None,
            samples_per_s: 0.0,
            last_ckpt,
        })
    }

    /// One step: the update, then the metrics line, the validation and the checkpoint when due.
    pub fn train_step(&mut self) -> Result<()> {
        let raw = self.loader.next_batch()?;
        let u = self.update(&raw)?;
        self.step += 1;
        self.last_loss = u.loss;
        self.last_stream = Some(raw.state_after);
        self.window.1 += raw.len();
        self.bar.inc(1);
        self.progress.inc();
        let (step, total) = (self.step, self.total);
        if step.is_multiple_of(self.cfg.train.log_every) || step == total {
            self.log(&u, &raw)?;
        }
        // Logged before the checkpoint, so a run killed in between drops the line on resume
        // (it is past the last checkpoint) and logs it again.
        if validate::is_val_step(step, total, self.cfg.train.val_every, self.cfg.train.checkpoint_every) {
            self.validate()?;
        }
        if step.is_multiple_of(self.cfg.train.checkpoint_every) || step == total {
            self.checkpoint(false)?;
        }
        Ok(())
    }

    /// The checkpoint a stop leaves: this step's, written now unless the step just wrote it.
    pub fn checkpoint_for_stop(&mut self) -> Result<PathBuf> {
        if self.last_ckpt.file_name().is_some_and(|n| n.to_string_lossy() == ckpt_name(self.step)) {
            return Ok(self.last_ckpt.clone());
        }
        self.checkpoint(true)?;
        Ok(self.last_ckpt.clone())
    }

    /// Writes the checkpoint of the current step (`stopped`: a stop's, off the grid). A regular
    /// one retires the stops' checkpoints before it ([`super::stop`]).
    fn checkpoint(&mut self, stopped: bool) -> Result<()> {
        let stream = self.last_stream.context("a checkpoint before the first step")?;
        let state = TrainState {
            step: self.step,
            total_steps: self.total,
            optimizer_t: self.opt.t,
            stream,
            last_loss: self.last_loss,
            stopped,
            weights_sha256: None,
        };
        let retire = if stopped { Vec::new() } else { obsolete_stop_checkpoints(&self.out, self.step) };
        let keep = self.cfg.train.keep_checkpoints;
        self.last_ckpt = save_checkpoint(&self.out, &self.varmap, &self.opt, &state, &self.files, keep, &retire)?;
        Ok(())
    }

    /// Forward, backward and the AdamW step on `raw`; a NaN / inf loss stops the run (nothing
    /// is saved, the last good checkpoint stays).
    fn update(&mut self, raw: &RawBatch) -> Result<Update> {
        let batch = to_batch(raw, &self.text, &self.at, &self.files.model_config, self.files.proprio_stats.as_ref())?;
        let lr = lr_at(&self.cfg.optim, self.step, self.total);
        let (vla, opt, clip, engine) = (&self.model, &mut self.opt, self.cfg.optim.grad_clip, self.cfg.train.engine);
        let (loss, acc, grad_norm) = model::in_pool(|| -> Result<(f64, f64, f64)> {
            let (loss, acc) = vla.loss_with(engine, &batch, true)?;
            let lv = f64::from(loss.to_scalar::<f32>()?);
            if !lv.is_finite() {
                return Ok((lv, 0.0, 0.0));
            }
            let grads = loss.backward()?;
            let gnorm = opt.grad_norm(&grads)?;
            let scale = if clip > 0.0 && gnorm > clip { clip / (gnorm + 1e-6) } else { 1.0 };
            opt.step(&grads, lr, scale)?;
            Ok((lv, f64::from(acc.to_scalar::<f32>()?), gnorm))
        })?;
        if !loss.is_finite() {
            self.bar.abandon();
            bail!(
                "loss became {loss} at step {} (lr {lr:.3e}); the run stopped without saving. The last good checkpoint is {} — lower optim.lr or check the data",
                self.step + 1,
                if self.last_ckpt.as_os_str().is_empty() {
                    "none (no checkpoint written yet)".to_string()
                } else {
                    self.last_ckpt.display().to_string()
                }
            );
        }
        Ok(Update { loss, acc, grad_norm, lr })
    }

    /// The training metrics line, with the samples/s of the window since the last one.
    fn log(&mut self, u: &Update, raw: &RawBatch) -> Result<()> {
        let sps = self.window.1 as f64 / self.window.0.elapsed().as_secs_f64().max(1e-9);
        self.samples_per_s = sps;
        self.window = (Instant::now(), 0);
        self.bar.set_message(format!("loss {:.4} acc {:.3} {sps:.0} samples/s", u.loss, u.acc));
        self.metrics.log(&serde_json::json!({
            "step": self.step, "loss": u.loss, "action_token_accuracy": u.acc, "lr": u.lr, "grad_norm": u.grad_norm,
            "samples_per_s": sps, "epoch": raw.state_after.epoch, "elapsed_s": self.started.elapsed().as_secs_f64(),
        }))
    }

    /// The validation loss over the held-out demos (when the run has any), logged on its own line.
    fn validate(&mut self) -> Result<()> {
        let Some(v) = &self.validation else { return Ok(()) };
        let t = Instant::now();
        let (set, text, at, files, opts, vla) =
            (&self.set, &self.text, &self.at, &self.files, &self.loader_opts, &self.model);
        let (sc, pos) = model::in_pool(|| v.score(set, text, at, files, opts, vla))?;
        let step = self.step;
        tracing::info!(
            "step {step}: val_loss {:.4} val_action_token_accuracy {:.3} ({} frames, {:.1} s)",
            sc.loss,
            sc.accuracy,
            sc.samples,
            t.elapsed().as_secs_f64()
        );
        let r3 = |v: Vec<f64>| v.into_iter().map(|x| (x * 1000.0).round() / 1000.0).collect::<Vec<_>>();
        self.metrics.log(&serde_json::json!({
            "step": step, "val_loss": sc.loss, "val_action_token_accuracy": sc.accuracy, "val_samples": sc.samples,
            "val_accuracy_by_dim": r3(pos.accuracy_by_dim()), "val_bin_error_by_dim": r3(pos.bin_error_by_dim()),
            "val_accuracy_by_step": r3(pos.accuracy_by_step()), "val_bin_error_by_step": r3(pos.bin_error_by_step()),
        }))?;
        self.window.0 += t.elapsed(); // samples/s counts training only
        Ok(())
    }

    /// Ends the progress bar and reports the run.
    pub fn finish(self, threads: usize) -> RunSummary {
        self.bar.finish();
        tracing::info!(
            "trained {} to step {} ({threads} threads); last checkpoint {}",
            self.out.display(),
            self.step,
            self.last_ckpt.display()
        );
        RunSummary {
            out: self.out,
            steps: self.step,
            last_loss: self.last_loss,
            last_checkpoint: self.last_ckpt,
            samples_per_s: self.samples_per_s,
            already_complete: false,
        }
    }
}

/// Writes `ckpt-<state.step>/` (weights, optimiser moments, `state.json`, the policy files) into
/// a temporary directory and publishes it as the run's `last`, keeping the newest `keep` and
/// removing `retire`.
fn save_checkpoint(
    run: &Path,
    varmap: &candle_nn::VarMap,
    opt: &AdamW,
    state: &TrainState,
    files: &PolicyFiles,
    keep: usize,
    retire: &[PathBuf],
) -> Result<PathBuf> {
    let step = state.step;
    let tmp = run.join(format!(".{}.tmp", ckpt_name(step)));
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).ok();
    }
    std::fs::create_dir_all(&tmp).with_context(|| format!("creating {}", tmp.display()))?;
    let weights = tmp.join(policy::weights::WEIGHTS);
    model::save_weights(varmap, &weights)?;
    opt.save(&tmp.join("optimizer.safetensors"))?;
    // The hash of the file as written, so every later load can check it is still these bytes.
    let state = TrainState { weights_sha256: Some(policy::weights::sha256_file(&weights)?), ..state.clone() };
    crate::rundir::write_json(&tmp.join("state.json"), &state)?;
    write_policy_files(&tmp, files)?;
    publish_checkpoint(run, &tmp, step, keep, retire)
}
