//! `Vla`, the whole policy (paper §3 / miniVLA): ViT + projector (+ proprio token) -> prefix
//! embeddings, then a causal LM over `[prefix | text | BOA | action tokens]` and a 256-way action
//! head. Training is teacher-forced cross-entropy on the 7 action tokens only; inference decodes
//! them greedily with a KV cache.

use crate::action_tokens::{ACTION_DIMS, N_BINS};
use crate::batch::{action_rows, check_inputs, lm_input_ids, text_rows, Batch};
use crate::config::{VlaConfig, PROPRIO_DIM};
use crate::image::patchify;
use crate::layers::{linear, INIT_STD};
use crate::lm::Lm;
use crate::ops::cross_entropy::{accuracy, argmax, cross_entropy};
use crate::ops::with_f32;
use crate::threads::in_pool;
use crate::vision::{Projector, VisionEncoder};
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

    /// Logits of the 7 action tokens under teacher forcing: [B * 7, 256] (row b * 7 + j).
    pub fn action_logits(&self, batch: &Batch, train: bool) -> Result<Tensor> {
        let b = check_inputs(&self.cfg, &batch.images, batch.wrist.as_ref(), batch.proprio.as_ref())?;
        let text = text_rows(&self.cfg, &batch.text_ids, &batch.text_len, b)?;
        let actions = action_rows(&batch.action_tokens, b)?;
        let prefix = self.prefix(&batch.images, batch.wrist.as_ref(), batch.proprio.as_ref(), train)?;
        let (ids, width) = lm_input_ids(&text, Some(&actions), ACTION_DIMS - 1, self.cfg.text_vocab_size);
        let tokens = self.lm.embed(&Tensor::from_vec(ids, (b, width), &Device::Cpu)?)?; // [B, W, D]
        let mut x = Tensor::cat(&[&prefix, &tokens], 1)?; // [B, T, D]
        if train && self.cfg.dropout > 0.0 {
            x = candle_nn::ops::dropout(&x, self.cfg.dropout)?;
        }
        let t = x.dim(1)?;
        let h = self.lm.forward_t(&x, train, None)?; // [B, T, D]
        let p = self.cfg.prefix_len();
        let rows: Vec<u32> = (0..b)
            .flat_map(|i| {
                let start = i * t + p + text[i].len();
                (0..ACTION_DIMS).map(move |j| (start + j) as u32)
            })
            .collect();
        let rows = Tensor::from_vec(rows, b * ACTION_DIMS, &Device::Cpu)?;
        let h = h.reshape((b * t, self.cfg.width))?.index_select(&rows, 0)?; // [B*7, D]
        self.action_head.forward(&self.lm.final_norm(&h)?) // [B*7, 256]
    }

    /// Mean cross-entropy over the 7 action tokens and action-token accuracy (both scalars).
    ///
    /// With `fused_attention` (the default) this runs the training engine (`crate::engine`):
    /// one fused op over all parameters whose gradient, when `train` is set, is computed in the
    /// same pass, so `loss.backward()` costs almost nothing. Otherwise it is `loss_layers`.
    pub fn loss(&self, batch: &Batch, train: bool) -> Result<(Tensor, Tensor)> {
        if self.cfg.fused_attention {
            crate::engine::loss(self, batch, train, None)
        } else {
            self.loss_layers(batch, train)
        }
    }

    /// `loss` through the Candle layer graph (`action_logits` + `ops::cross_entropy`): the
    /// reference the engine is tested against, and the path of `fused_attention = false`.
    pub fn loss_layers(&self, batch: &Batch, train: bool) -> Result<(Tensor, Tensor)> {
        let logits = self.action_logits(batch, train)?;
        let targets: Vec<u32> = batch.action_tokens.flatten_all()?.to_vec1::<u32>()?;
        let loss = cross_entropy(&logits, &targets)?;
        let acc = accuracy(&logits, &targets)?;
        Ok((loss, Tensor::new(acc, &Device::Cpu)?))
    }

    /// Greedy batched decoding of the 7 action tokens with a KV cache.
    pub fn predict(
        &self,
        images: &Tensor,
        wrist: Option<&Tensor>,
        proprio: Option<&Tensor>,
        text_ids: &Tensor,
        text_len: &[usize],
    ) -> Result<Vec<[u32; ACTION_DIMS]>> {
        Ok(self.predict_with_logits(images, wrist, proprio, text_ids, text_len)?.0)
    }

    /// `predict`, also returning the logits of every decoding step: [B, 7, 256].
    pub fn predict_with_logits(
        &self,
        images: &Tensor,
        wrist: Option<&Tensor>,
        proprio: Option<&Tensor>,
        text_ids: &Tensor,
        text_len: &[usize],
    ) -> Result<(Vec<[u32; ACTION_DIMS]>, Tensor)> {
        in_pool(|| self.decode(images, wrist, proprio, text_ids, text_len))
    }

    fn decode(
        &self,
        images: &Tensor,
        wrist: Option<&Tensor>,
        proprio: Option<&Tensor>,
        text_ids: &Tensor,
        text_len: &[usize],
    ) -> Result<(Vec<[u32; ACTION_DIMS]>, Tensor)> {
        let b = check_inputs(&self.cfg, images, wrist, proprio)?;
        let text = text_rows(&self.cfg, text_ids, text_len, b)?;
        let prefix = self.prefix(images, wrist, proprio, false)?;
        let (ids, width) = lm_input_ids(&text, None, 0, self.cfg.text_vocab_size);
        let tokens = self.lm.embed(&Tensor::from_vec(ids, (b, width), &Device::Cpu)?)?;
        let x = Tensor::cat(&[&prefix, &tokens], 1)?; // [B, T0, D]
        let t0 = x.dim(1)?;
        let p = self.cfg.prefix_len();
        let mut cache = self.lm.new_cache(b, t0 + ACTION_DIMS - 1);
        let h = self.lm.forward_t(&x, false, Some(&mut cache))?; // [B, T0, D]
        let rows: Vec<u32> = (0..b).map(|i| (i * t0 + p + text[i].len()) as u32).collect();
        let mut h = h.reshape((b * t0, self.cfg.width))?.index_select(&Tensor::new(rows, &Device::Cpu)?, 0)?; // [B, D]
        let mut out = vec![[0u32; ACTION_DIMS]; b];
        let mut logits_all = Vec::with_capacity(b * ACTION_DIMS * N_BINS);
        for j in 0..ACTION_DIMS {
            let logits = self.action_head.forward(&self.lm.final_norm(&h)?)?; // [B, 256]
            let step = with_f32(&logits, "predict", |l| Ok(l.to_vec()))?;
            for (i, row) in step.chunks_exact(N_BINS).enumerate() {
                out[i][j] = argmax(row) as u32;
            }
            logits_all.push(step);
            if j + 1 == ACTION_DIMS {
                break;
            }
            let ids: Vec<u32> = out.iter().map(|a| self.cfg.text_vocab_size as u32 + a[j]).collect();
            let x = self.lm.embed(&Tensor::from_vec(ids, (b, 1), &Device::Cpu)?)?; // [B, 1, D]
            let pos: Vec<usize> = text.iter().map(|t| p + t.len() + 1 + j).collect();
            h = self.lm.decode_step(&x, &mut cache, &pos)?.squeeze(1)?; // [B, D]
        }
        // logits_all is [7][B * 256]; reorder to [B, 7, 256].
        let mut flat = vec![0f32; b * ACTION_DIMS * N_BINS];
        for (j, step) in logits_all.iter().enumerate() {
            for i in 0..b {
                flat[(i * ACTION_DIMS + j) * N_BINS..][..N_BINS].copy_from_slice(&step[i * N_BINS..][..N_BINS]);
            }
        }
        Ok((out, Tensor::from_vec(flat, (b, ACTION_DIMS, N_BINS), &Device::Cpu)?))
    }
}
