//! `Vla`, the whole policy (paper §III-A / miniVLA): ViT + projector (+ proprio token) -> prefix
//! embeddings, then a causal LM over `[prefix | text | BOA | action slots]` (`crate::sequence`) and a
//! 256-way action head. Training is cross-entropy on the chunk's K x 7 action tokens only.
//! Inference is one forward pass with parallel decoding (OFT-style query slots), or greedy
//! KV-cached decoding of the tokens one by one when autoregressive.

use super::layers::{linear, INIT_STD};
use super::lm::Lm;
use super::vision::{Projector, VisionEncoder};
use crate::batch::{action_rows, check_inputs, lm_input_ids, text_rows, Batch};
use crate::config::{TrainEngine, VlaConfig};
use crate::image::patchify;
use crate::ops::cross_entropy::{accuracy, argmax, cross_entropy};
use crate::ops::with_f32;
use crate::sequence::{ACTION_DIM, N_BINS, PROPRIO_DIM};
use crate::threads::in_pool;
use candle_core::{Device, Module, ModuleT, Result, Tensor};
use candle_nn::{Linear, VarBuilder};

#[derive(Debug, Clone)]
pub struct Vla {
    cfg: VlaConfig,
    pub(crate) vision: VisionEncoder,
    pub(crate) projector: Projector,
    pub(crate) proprio: Option<Linear>,
    pub(crate) lm: Lm,
    pub(crate) action_head: Linear,
}

impl Vla {
    /// Builds (or, with a VarBuilder over existing weights, binds) every parameter. Names:
    /// `vision.*`, `projector.*`, `proprio.*`, `lm.*`, `action_head.weight`.
    pub fn new(cfg: &VlaConfig, vb: VarBuilder) -> Result<Self> {
        cfg.validate().map_err(|e| candle_core::Error::Msg(e.to_string()))?;
        Ok(Self {
            cfg: cfg.clone(),
            vision: VisionEncoder::new(cfg, vb.pp("vision"))?,
            projector: Projector::new(cfg, vb.pp("projector"))?,
            proprio: if cfg.use_proprio {
                Some(linear(PROPRIO_DIM, cfg.width, true, INIT_STD, vb.pp("proprio"))?)
            } else {
                None
            },
            lm: Lm::new(cfg, vb.pp("lm"))?,
            action_head: linear(cfg.width, N_BINS, false, INIT_STD, vb.pp("action_head"))?,
        })
    }

    pub fn config(&self) -> &VlaConfig {
        &self.cfg
    }

    /// Image (+ wrist) tokens and the proprio token: [B, prefix_len, D].
    fn prefix(&self, images: &Tensor, wrist: Option<&Tensor>, proprio: Option<&Tensor>, train: bool) -> Result<Tensor> {
        let b = images.dim(0)?;
        let wrist = if self.cfg.use_wrist { wrist } else { None };
        let patches = patchify(images, wrist, self.cfg.image_size, self.cfg.patch_size)?; // [B*C, N, 3p^2]
        let feats = self.vision.forward_t(&patches, train)?; // [B*C, N, Dv]
        let n = self.cfg.patches_per_image() * self.cfg.num_cameras();
        let img = self.projector.forward(&feats)?.reshape((b, n, self.cfg.width))?; // [B, C*N, D]
        match (&self.proprio, proprio) {
            (Some(lin), Some(p)) => {
                let tok = lin.forward(p)?.unsqueeze(1)?; // [B, 1, D]
                Tensor::cat(&[&img, &tok], 1)
            }
            _ => Ok(img),
        }
    }

    /// The LM input after the prefix, embedded: [B, W, D] for `text | BOA | slot inputs`.
    fn embed_inputs(&self, text: &[Vec<u32>], actions: Option<&[Vec<u32>]>) -> Result<Tensor> {
        let (ids, width) = lm_input_ids(&self.cfg.layout(), text, actions);
        self.lm.embed(&Tensor::from_vec(ids, (text.len(), width), &Device::Cpu)?)
    }

    /// Hidden states [B*S, D] of every sample's S action rows, from LM output `h` [B, T, D].
    fn action_rows_of(&self, h: &Tensor, text: &[Vec<u32>]) -> Result<Tensor> {
        let (b, t, _) = h.dims3()?;
        let layout = self.cfg.layout();
        let s = layout.action_tokens();
        let rows: Vec<u32> = text
            .iter()
            .enumerate()
            .flat_map(|(i, tx)| {
                let start = i * t + layout.first_action_row(tx.len());
                (0..s).map(move |j| (start + j) as u32)
            })
            .collect();
        let rows = Tensor::from_vec(rows, b * s, &Device::Cpu)?;
        h.reshape((b * t, self.cfg.width))?.index_select(&rows, 0)
    }

    /// Logits of the S = chunk x 7 action tokens (teacher-forced when autoregressive):
    /// [B * S, 256] (row b * S + j).
    pub fn action_logits(&self, batch: &Batch, train: bool) -> Result<Tensor> {
        let b = check_inputs(&self.cfg, &batch.images, batch.wrist.as_ref(), batch.proprio.as_ref())?;
        let text = text_rows(&self.cfg, &batch.text_ids, &batch.text_len, b)?;
        let actions = action_rows(&self.cfg, &batch.action_tokens, b)?;
        let prefix = self.prefix(&batch.images, batch.wrist.as_ref(), batch.proprio.as_ref(), train)?;
        let tokens = self.embed_inputs(&text, Some(&actions))?; // [B, W, D]
        let mut x = Tensor::cat(&[&prefix, &tokens], 1)?; // [B, T, D]
        if train && self.cfg.dropout > 0.0 {
            x = candle_nn::ops::dropout(&x, self.cfg.dropout)?;
        }
        let h = self.lm.forward_t(&x, train, None)?; // [B, T, D]
        let h = self.action_rows_of(&h, &text)?; // [B*S, D]
        self.action_head.forward(&self.lm.final_norm(&h)?) // [B*S, 256]
    }

    /// Mean cross-entropy over the S action tokens and action-token accuracy (both scalars),
    /// through the training engine (`crate::engine`): one fused op over all parameters whose
    /// gradient, when `train` is set, is computed in the same pass, so `loss.backward()` costs
    /// almost nothing.
    pub fn loss(&self, batch: &Batch, train: bool) -> Result<(Tensor, Tensor)> {
        crate::engine::loss(self, batch, train, None)
    }

    /// The loss through `engine`: [`Vla::loss`] or [`Vla::loss_layers`].
    pub fn loss_with(&self, engine: TrainEngine, batch: &Batch, train: bool) -> Result<(Tensor, Tensor)> {
        match engine {
            TrainEngine::Fused => self.loss(batch, train),
            TrainEngine::Graph => self.loss_layers(batch, train),
        }
    }

    /// `loss` through the Candle layer graph (`action_logits` + `ops::cross_entropy`): the
    /// reference the engine is tested against, and the path of `train.engine = "graph"`.
    pub fn loss_layers(&self, batch: &Batch, train: bool) -> Result<(Tensor, Tensor)> {
        let logits = self.action_logits(batch, train)?;
        let targets: Vec<u32> = batch.action_tokens.flatten_all()?.to_vec1::<u32>()?;
        let loss = cross_entropy(&logits, &targets)?;
        let acc = accuracy(&logits, &targets)?;
        Ok((loss, Tensor::new(acc, &Device::Cpu)?))
    }

    /// Greedy decoding of every sample's chunk: outer index the sample, inner the K actions in
    /// time order. Parallel decoding is one forward pass; autoregressive decoding runs S steps
    /// with a KV cache.
    pub fn predict(
        &self,
        images: &Tensor,
        wrist: Option<&Tensor>,
        proprio: Option<&Tensor>,
        text_ids: &Tensor,
        text_len: &[usize],
    ) -> Result<Vec<Vec<[u32; ACTION_DIM]>>> {
        Ok(self.predict_with_logits(images, wrist, proprio, text_ids, text_len)?.0)
    }

    /// `predict`, also returning the logits of every action token: [B, S, 256].
    pub fn predict_with_logits(
        &self,
        images: &Tensor,
        wrist: Option<&Tensor>,
        proprio: Option<&Tensor>,
        text_ids: &Tensor,
        text_len: &[usize],
    ) -> Result<(Vec<Vec<[u32; ACTION_DIM]>>, Tensor)> {
        in_pool(|| {
            let b = check_inputs(&self.cfg, images, wrist, proprio)?;
            let text = text_rows(&self.cfg, text_ids, text_len, b)?;
            let prefix = self.prefix(images, wrist, proprio, false)?;
            let (tokens, logits) = if self.cfg.parallel_decoding {
                self.decode_parallel(&prefix, &text)?
            } else {
                self.decode_steps(&prefix, &text)?
            };
            let chunks = tokens
                .iter()
                .map(|row| {
                    row.chunks_exact(ACTION_DIM)
                        .map(|c| {
                            let mut a = [0u32; ACTION_DIM];
                            a.copy_from_slice(c);
                            a
                        })
                        .collect()
                })
                .collect();
            Ok((chunks, logits))
        })
    }

    /// All S tokens from one forward pass over `[prefix | text | BOA | query slots]`.
    fn decode_parallel(&self, prefix: &Tensor, text: &[Vec<u32>]) -> Result<(Vec<Vec<u32>>, Tensor)> {
        let b = text.len();
        let s = self.cfg.action_tokens();
        let x = Tensor::cat(&[prefix, &self.embed_inputs(text, None)?], 1)?; // [B, T, D]
        let h = self.lm.forward_t(&x, false, None)?; // [B, T, D]
        let h = self.action_rows_of(&h, text)?; // [B*S, D]
        let logits = self.action_head.forward(&self.lm.final_norm(&h)?)?; // [B*S, 256]
        let flat = with_f32(&logits, "predict", |l| Ok(l.to_vec()))?;
        let tokens =
            flat.chunks_exact(s * N_BINS).map(|r| r.chunks_exact(N_BINS).map(|l| argmax(l) as u32).collect()).collect();
        Ok((tokens, Tensor::from_vec(flat, (b, s, N_BINS), &Device::Cpu)?))
    }

    /// S greedy steps with a KV cache, each feeding the previous token back.
    fn decode_steps(&self, prefix: &Tensor, text: &[Vec<u32>]) -> Result<(Vec<Vec<u32>>, Tensor)> {
        let b = text.len();
        let layout = self.cfg.layout();
        let s = layout.action_tokens();
        let x = Tensor::cat(&[prefix, &self.embed_inputs(text, None)?], 1)?; // [B, T0, D]
        let t0 = x.dim(1)?;
        let mut cache = self.lm.new_cache(b, t0 + s - 1);
        let h = self.lm.forward_t(&x, false, Some(&mut cache))?; // [B, T0, D]
        let rows: Vec<u32> =
            text.iter().enumerate().map(|(i, t)| (i * t0 + layout.first_action_row(t.len())) as u32).collect();
        let mut h = h.reshape((b * t0, self.cfg.width))?.index_select(&Tensor::new(rows, &Device::Cpu)?, 0)?; // [B, D]
        let mut out = vec![Vec::with_capacity(s); b];
        let mut flat = vec![0f32; b * s * N_BINS];
        for j in 0..s {
            let logits = self.action_head.forward(&self.lm.final_norm(&h)?)?; // [B, 256]
            let step = with_f32(&logits, "predict", |l| Ok(l.to_vec()))?;
            for (i, row) in step.chunks_exact(N_BINS).enumerate() {
                out[i].push(argmax(row) as u32);
                flat[(i * s + j) * N_BINS..][..N_BINS].copy_from_slice(row);
            }
            if j + 1 == s {
                break;
            }
            let ids: Vec<u32> = out.iter().map(|a| layout.action_id(a[j])).collect();
            let x = self.lm.embed(&Tensor::from_vec(ids, (b, 1), &Device::Cpu)?)?; // [B, 1, D]
            let pos: Vec<usize> = text.iter().map(|t| layout.first_action_row(t.len()) + 1 + j).collect();
            h = self.lm.decode_step(&x, &mut cache, &pos)?.squeeze(1)?; // [B, D]
        }
        Ok((out, Tensor::from_vec(flat, (b, s, N_BINS), &Device::Cpu)?))
    }
}
