//! One observation to one action chunk: the model of a policy directory with the preprocessing
//! training used (`trainer::to_batch` over the loader), and KV-cached greedy decoding.
//!
//! - the agentview frame (upright, rendered at the datagen size) goes through
//!   `data::loader::resize` to `model_config.image_size`, then `model::hwc_u8_to_tensor`;
//!   the wrist frame likewise when the model uses it;
//! - proprio is `[ee_pos(3), ee_axis_angle(3), gripper_qpos(2)]`, as the datasets store
//!   `ee_states` + `gripper_states`, standardised with the checkpoint's `proprio_stats.json`
//!   when it has one, only with `use_proprio`;
//! - the prompt is encoded with the checkpoint's tokenizer.
//!
//! Each query decodes the K actions of a chunk (`model.chunk`); each action's 7 tokens become
//! continuous values through the run's `ActionTokenizer` (bin centres, de-normalised with
//! q01/q99; the gripper exactly ±1), each token the argmax or, with median decoding, the
//! median bin of its logits.
use crate::chunking::Action;
use crate::error::{PolicyError, Result};
use candle_core::{Device, Tensor};
use data::format::Image;
use model::{ActionStats, ActionTokenizer, ProprioStats, TextTokenizer, Vla, VlaConfig};
use std::path::Path;

/// An instruction, encoded.
#[derive(Debug, Clone)]
pub struct Prompt {
    pub text: String,
    pub ids: Vec<u32>,
    pub len: usize,
}

/// What one query reads: upright `image_size` x `image_size` RGB frames and the raw proprio
/// vector in the datasets' order.
#[derive(Debug, Clone, Copy)]
pub struct Frames<'a> {
    pub image_size: usize,
    pub agentview: &'a [u8],
    pub wrist: Option<&'a [u8]>,
    pub proprio: [f32; model::PROPRIO_DIM],
}

/// The loaded model with its tokenizer and statistics.
pub struct Policy {
    model: Vla,
    _varmap: candle_nn::VarMap,
    cfg: VlaConfig,
    actions: ActionTokenizer,
    tokenizer: TextTokenizer,
    /// The checkpoint's `proprio_stats.json` (None: trained on raw proprio, fed raw).
    proprio_stats: Option<ProprioStats>,
}

/// Resizes one upright `render` x `render` frame to the model's input size, as the loader does.
pub fn prepare_frame(frame: &[u8], render: usize, model_size: usize) -> Result<Vec<u8>> {
    let img = Image::new(render, render, frame.to_vec()).map_err(PolicyError::Policy)?;
    Ok(data::loader::resize(&img, model_size))
}

impl Policy {
    /// The model of `weights` under `cfg`, with the checkpoint's statistics and tokenizer.
    pub fn new(
        cfg: VlaConfig,
        weights: &Path,
        action_stats: ActionStats,
        proprio_stats: Option<ProprioStats>,
        tokenizer: TextTokenizer,
    ) -> Result<Self> {
        let (varmap, model) =
            model::load_model(&cfg, weights).map_err(|e| PolicyError::Policy(format!("{}: {e}", weights.display())))?;
        let stats_file = weights.with_file_name("action_stats.json");
        let actions = ActionTokenizer::new(action_stats)
            .map_err(|e| PolicyError::Policy(format!("{}: {e}", stats_file.display())))?;
        Ok(Self { model, _varmap: varmap, cfg, actions, tokenizer, proprio_stats })
    }

    /// A policy over an already built model (tests, freshly initialised weights).
    pub fn from_model(
        model: Vla,
        varmap: candle_nn::VarMap,
        cfg: VlaConfig,
        actions: ActionTokenizer,
        proprio_stats: Option<ProprioStats>,
        tokenizer: TextTokenizer,
    ) -> Self {
        Self { model, _varmap: varmap, cfg, actions, tokenizer, proprio_stats }
    }

    pub fn config(&self) -> &VlaConfig {
        &self.cfg
    }

    pub fn proprio_stats(&self) -> Option<&ProprioStats> {
        self.proprio_stats.as_ref()
    }

    pub fn set_proprio_stats(&mut self, stats: Option<ProprioStats>) {
        self.proprio_stats = stats;
    }

    /// Encodes an instruction with the checkpoint's tokenizer, warning (with `label`) about
    /// words it does not know and prompts cut to the model's text length.
    pub fn encode_prompt(&self, label: &str, text: &str) -> Result<Prompt> {
        let enc = self.tokenizer.encode(text).map_err(|e| PolicyError::Policy(e.to_string()))?;
        if enc.ids[..enc.len].contains(&self.tokenizer.unk_id()) {
            tracing::warn!("{label}: the prompt {text:?} has words the checkpoint's tokenizer does not know");
        }
        if enc.truncated {
            tracing::warn!("{label}: the prompt {text:?} was cut to {} tokens", enc.len);
        }
        Ok(Prompt { text: text.to_string(), ids: enc.ids, len: enc.len })
    }

    /// The proprio token's input: `raw`, standardised as in training when the checkpoint has
    /// statistics (`trainer::to_batch` applies the same `ProprioStats`).
    pub fn proprio_input(&self, raw: [f32; model::PROPRIO_DIM]) -> [f32; model::PROPRIO_DIM] {
        match &self.proprio_stats {
            Some(s) => s.normalized(raw),
            None => raw,
        }
    }

    /// The K actions predicted from one observation (batch 1, one forward pass), in time order.
    pub fn predict_chunk(&self, prompt: &Prompt, obs: &Frames<'_>, median_decoding: bool) -> Result<Vec<Action>> {
        let (n, r) = (self.cfg.image_size, obs.image_size);
        let frame = prepare_frame(obs.agentview, r, n)?;
        let images = model::hwc_u8_to_tensor(&[&frame], n, n)?;
        let wrist = if self.cfg.use_wrist {
            let w = obs.wrist.ok_or_else(|| {
                PolicyError::Policy("the model uses the wrist camera but the simulator sent none".into())
            })?;
            let f = prepare_frame(w, r, n)?;
            Some(model::hwc_u8_to_tensor(&[&f], n, n)?)
        } else {
            None
        };
        let proprio = if self.cfg.use_proprio {
            Some(Tensor::from_vec(self.proprio_input(obs.proprio).to_vec(), (1, model::PROPRIO_DIM), &Device::Cpu)?)
        } else {
            None
        };
        let w = prompt.len.max(1);
        let text = Tensor::from_vec(prompt.ids[..w].to_vec(), (1, w), &Device::Cpu)?;
        let chunk = if median_decoding {
            let (_, logits) =
                self.model.predict_with_logits(&images, wrist.as_ref(), proprio.as_ref(), &text, &[prompt.len])?;
            median_chunk(&logits.flatten_to(logits.rank().saturating_sub(2))?.to_vec2::<f32>()?)?
        } else {
            let tokens = self.model.predict(&images, wrist.as_ref(), proprio.as_ref(), &text, &[prompt.len])?;
            tokens.into_iter().next().ok_or_else(|| PolicyError::Policy("the model returned no action".into()))?
        };
        Ok(chunk.iter().map(|t| self.actions.decode(t)).collect())
    }
}

/// The chunk of one observation from its action-token logits `[S, 256]` (S = K x 7, row k*7 + j
/// = dim j of action k), each token its median bin.
fn median_chunk(rows: &[Vec<f32>]) -> Result<Vec<[u32; model::ACTION_DIM]>> {
    if rows.is_empty() || !rows.len().is_multiple_of(model::ACTION_DIM) {
        return Err(PolicyError::Policy(format!("{} action-token rows are not whole actions", rows.len())));
    }
    Ok(rows.chunks_exact(model::ACTION_DIM).map(|a| std::array::from_fn(|d| model::median_bin(&a[d]))).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_are_resized_like_the_loader() {
        let frame: Vec<u8> = (0..128 * 128 * 3).map(|i| (i % 251) as u8).collect();
        let img = Image::new(128, 128, frame.clone()).unwrap();
        assert_eq!(prepare_frame(&frame, 128, 64).unwrap(), data::loader::resize(&img, 64));
        assert_eq!(prepare_frame(&frame, 128, 128).unwrap(), frame);
        assert!(prepare_frame(&frame[..10], 128, 64).is_err());
    }

    #[test]
    fn median_chunks_are_whole_actions_of_median_bins() {
        let row = |peak: usize| (0..256).map(|b| if b == peak { 9.0 } else { 0.0 }).collect::<Vec<f32>>();
        let rows: Vec<Vec<f32>> = (0..14).map(row).collect();
        let c = median_chunk(&rows).unwrap();
        assert_eq!(c, vec![[0, 1, 2, 3, 4, 5, 6], [7, 8, 9, 10, 11, 12, 13]]);
        assert!(median_chunk(&rows[..5]).is_err());
    }
}
