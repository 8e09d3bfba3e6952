//! The training engine: the whole VLA loss (paper §III-A's miniVLA policy, cross-entropy on the
//! chunk's K x 7 action tokens) as ONE differentiable Candle op, written on raw f32
//! buffers with hand-derived backward passes.
//!
//! Why: with one Candle op per layer, a training step spends about half its time outside the
//! matrix products (gradient buffers zero-filled and added per op, a rayon fork-join per op that
//! stalls whenever another process holds one of the two cores, page faults on fresh buffers).
//! Here the batch is split into micro-batches that rayon hands out to its threads; each runs the
//! full forward and backward single-threaded in a reused per-thread workspace into its own
//! gradient vector (summed in a fixed order, so results do not depend on the scheduling), so a
//! step has one parallel region and no per-op allocation.
//!
//! Interface: the op's input is the concatenation of every parameter (`params::ParamLayout`);
//! Candle's `cat` backward hands each variable its slice of the returned gradient, so
//! `loss.backward()` and any optimiser over the `VarMap` work as with the layer graph. When the
//! loss is built for training (`train` and tracked variables), the gradient is computed in the
//! same pass as the loss and `backward` only scales it by the incoming gradient; otherwise
//! `backward` recomputes it. Dropout masks come from a seed drawn per call.
//!
//! The layer graph (`Vla::loss_layers`) stays the reference: the tests check that both give the
//! same loss and gradients.

mod attention;
mod block;
mod gemm;
mod kernels;
mod mlp;
mod params;
mod pass;
mod tail;

use crate::batch::{action_rows, check_inputs, text_rows, Batch};
use crate::config::VlaConfig;
use crate::graph::Vla;
use crate::image::patchify_vec;
use crate::ops::rope::RopeTable;
use crate::ops::slice_f32;
use candle_core::{bail, CpuStorage, CustomOp1, DType, Device, Layout, Result, Shape, Tensor};
use params::ParamLayout;
use pass::{run, EngineBatch, Model, Outcome, Train, Workspace};
use rayon::prelude::*;
use std::cell::RefCell;
use std::sync::{Arc, Mutex};

thread_local! {
    /// Activations and scratch of the micro-batches this thread runs (kept across steps).
    static WORKSPACE: RefCell<Workspace> = RefCell::new(Workspace::default());
}

/// Samples per micro-batch: at most 8 (larger products run faster, measured best at 8 for both
/// presets on one thread), with at least four tasks (two per thread on this 2-core machine, so
/// that when another process delays one thread the other takes over its share); tasks are
/// balanced in size. It depends on the batch size only, never on the thread count: the
/// micro-batch split fixes the dropout masks and the order of the gradient sums, so the same
/// seed gives the same losses with any number of threads.
pub(crate) fn micro_batch_size(batch: usize) -> usize {
    let tasks = 4usize.max(batch.div_ceil(8)).min(batch.max(1));
    batch.div_ceil(tasks).max(1)
}

#[derive(Default)]
struct OpState {
    grad: Option<Vec<f32>>,
    acc: f32,
}

struct LossOp {
    cfg: VlaConfig,
    layout: ParamLayout,
    rope: Arc<RopeTable>,
    data: Arc<EngineBatch>,
    /// Dropout probability and seed when training with dropout.
    dropout: Option<(f32, u64)>,
    /// Compute the gradient in the forward pass.
    eager_grad: bool,
    state: Arc<Mutex<OpState>>,
}

impl LossOp {
    /// Mean loss, accuracy and (optionally) the flat gradient of the mean loss.
    fn compute(&self, params: &[f32], with_grad: bool) -> Result<(f32, f32, Option<Vec<f32>>)> {
        if params.len() != self.layout.total {
            bail!("training engine: {} parameters, the layout has {}", params.len(), self.layout.total);
        }
        let b = self.data.text.len();
        let mb = micro_batch_size(b);
        let chunks: Vec<_> = (0..b).step_by(mb).map(|s| s..(s + mb).min(b)).collect();
        let model = Model { cfg: &self.cfg, lay: &self.layout, rope: &self.rope, params };
        let n_act = self.cfg.action_tokens();
        let scale = 1.0 / (b * n_act) as f32;
        // One gradient buffer per micro-batch, summed in a fixed order afterwards: the result does
        // not depend on which thread ran which micro-batch (runs are bit-for-bit reproducible).
        let outcomes: Vec<(Outcome, Vec<f32>)> = chunks
            .into_par_iter()
            .map(|range| {
                let mut g = if with_grad { vec![0f32; params.len()] } else { Vec::new() };
                let o = WORKSPACE.with(|ws| {
                    let mut ws = ws.borrow_mut();
                    let train = with_grad.then(|| Train { grads: &mut g[..], scale });
                    run(&model, &self.data, range, &mut ws, train, self.dropout)
                });
                (o, g)
            })
            .collect();
        let (mut loss, mut hits) = (0f64, 0usize);
        let mut grads = Vec::with_capacity(outcomes.len());
        for (o, g) in outcomes {
            loss += o.loss_sum;
            hits += o.hits;
            grads.push(g);
        }
        let denom = (b * n_act) as f64;
        let grad = if with_grad && !grads.is_empty() {
            let mut first = grads.remove(0);
            const CHUNK: usize = 1 << 14;
            first.par_chunks_mut(CHUNK).enumerate().for_each(|(i, acc)| {
                for other in &grads {
                    kernels::add_assign(acc, &other[i * CHUNK..(i * CHUNK + acc.len()).min(other.len())]);
                }
            });
            Some(first)
        } else {
            None
        };
        Ok(((loss / denom) as f32, (hits as f64 / denom) as f32, grad))
    }

    fn lock(&self) -> Result<std::sync::MutexGuard<'_, OpState>> {
        self.state.lock().map_err(|_| candle_core::Error::Msg("training engine state poisoned".into()))
    }
}

impl CustomOp1 for LossOp {
    fn name(&self) -> &'static str {
        "vla-loss"
    }

    fn cpu_fwd(&self, st: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let params = slice_f32(st, l, self.name())?;
        let (loss, acc, grad) = self.compute(params, self.eager_grad)?;
        let mut s = self.lock()?;
        s.acc = acc;
        s.grad = grad;
        Ok((CpuStorage::F32(vec![loss]), Shape::from(())))
    }

    fn bwd(&self, arg: &Tensor, _res: &Tensor, grad_res: &Tensor) -> Result<Option<Tensor>> {
        let cached = self.lock()?.grad.take();
        let mut g = match cached {
            Some(g) => g,
            None => {
                let params = arg.contiguous()?;
                let (st, l) = params.storage_and_layout();
                let candle_core::Storage::Cpu(cpu) = &*st else { bail!("vla-loss: only the CPU device is supported") };
                let (_, _, g) = self.compute(slice_f32(cpu, l, self.name())?, true)?;
                g.unwrap_or_default()
            }
        };
        let s = grad_res.to_dtype(DType::F32)?.to_scalar::<f32>()?;
        if s != 1.0 {
            g.par_chunks_mut(1 << 14).for_each(|c| c.iter_mut().for_each(|v| *v *= s));
        }
        Ok(Some(Tensor::from_vec(g, arg.shape(), arg.device())?))
    }
}

/// The engine's form of a batch (validated like the layer graph's inputs).
fn engine_batch(cfg: &VlaConfig, batch: &Batch) -> Result<EngineBatch> {
    let b = check_inputs(cfg, &batch.images, batch.wrist.as_ref(), batch.proprio.as_ref())?;
    let text = text_rows(cfg, &batch.text_ids, &batch.text_len, b)?;
    let actions = action_rows(cfg, &batch.action_tokens, b)?;
    let wrist = if cfg.use_wrist { batch.wrist.as_ref() } else { None };
    let (patches, ..) = patchify_vec(&batch.images, wrist, cfg.image_size, cfg.patch_size)?;
    let proprio = match (&batch.proprio, cfg.use_proprio) {
        (Some(p), true) => Some(p.contiguous()?.flatten_all()?.to_vec1::<f32>()?),
        _ => None,
    };
    Ok(EngineBatch { patches, proprio, text, actions })
}

/// Mean action-token cross-entropy and accuracy (scalars) through the engine; `seed` fixes the
/// dropout masks (drawn at random when `None`).
pub(crate) fn loss(vla: &Vla, batch: &Batch, train: bool, seed: Option<u64>) -> Result<(Tensor, Tensor)> {
    let cfg = vla.config();
    let data = Arc::new(engine_batch(cfg, batch)?);
    let (layout, tensors) = ParamLayout::of(vla)?;
    let rope = match vla.lm.layers.first().and_then(|l| l.self_attn.rope.clone()) {
        Some(r) => r,
        None => bail!("training engine: the LM has no RoPE table"),
    };
    let flat: Vec<Tensor> = tensors.iter().map(|t| t.flatten_all()).collect::<Result<_>>()?;
    let flat = Tensor::cat(&flat, 0)?;
    let dropout = (train && cfg.dropout > 0.0).then(|| (cfg.dropout, seed.unwrap_or_else(rand::random)));
    let state = Arc::new(Mutex::new(OpState::default()));
    let op = LossOp {
        cfg: cfg.clone(),
        layout,
        rope,
        data,
        dropout,
        eager_grad: train && flat.track_op(),
        state: state.clone(),
    };
    let loss = flat.apply_op1(op)?;
    let acc = state.lock().map_err(|_| candle_core::Error::Msg("training engine state poisoned".into()))?.acc;
    Ok((loss, Tensor::new(acc, &Device::Cpu)?))
}

#[cfg(test)]
mod tests;
