//! `Batch`, the training input, and the assembly of the LM token sequence.
//!
//! Each sample's LM sequence is `[prefix | text[..len] | BOA | a_0 .. a_5 | pad ..]`: its real
//! tokens are contiguous from position 0 and padding comes only after them, so under the causal
//! mask no real token ever attends to padding and the result is independent of how much padding
//! there is (tested). Hidden states at positions `prefix + len + j` predict action token j.
//! Sequences are cut to the longest text in the batch, not to the tokenizer's `max_len`.

use crate::action_tokens::{ACTION_DIMS, N_BINS};
use crate::config::{VlaConfig, PROPRIO_DIM};
use candle_core::{bail, DType, Result, Tensor};

/// One training batch (all tensors on the CPU).
#[derive(Debug, Clone)]
pub struct Batch {
    /// Agentview images, f32 [B, 3, H, W] in [0, 1].
    pub images: Tensor,
    /// Wrist images, same layout; required when the config has `use_wrist`.
    pub wrist: Option<Tensor>,
    /// Proprioception f32 [B, 8] (eef pos 3, axis-angle 3, gripper qpos 2); required with `use_proprio`.
    pub proprio: Option<Tensor>,
    /// Text token ids, u32 [B, L], right-padded.
    pub text_ids: Tensor,
    /// Real text tokens per sample (each <= L and <= `max_text_len`).
    pub text_len: Vec<usize>,
    /// Action tokens, u32 [B, 7], each < 256.
    pub action_tokens: Tensor,
}

/// Validates the observation inputs against the config; returns the batch size.
pub(crate) fn check_inputs(
    cfg: &VlaConfig,
    images: &Tensor,
    wrist: Option<&Tensor>,
    proprio: Option<&Tensor>,
) -> Result<usize> {
    let b = images.dim(0)?;
    if b == 0 {
        bail!("empty batch");
    }
    if cfg.use_wrist && wrist.is_none() {
        bail!("the model config has use_wrist = true but no wrist images were given");
    }
    if cfg.use_proprio {
        match proprio {
            None => bail!("the model config has use_proprio = true but no proprio tensor was given"),
            Some(p) if p.dims() != [b, PROPRIO_DIM] || p.dtype() != DType::F32 => {
                bail!("proprio: expected f32 [{b}, {PROPRIO_DIM}], got {:?} {:?}", p.dtype(), p.dims())
            }
            Some(_) => {}
        }
    }
    Ok(b)
}

/// The real text tokens of every sample, validated against the config.
pub(crate) fn text_rows(cfg: &VlaConfig, text_ids: &Tensor, text_len: &[usize], b: usize) -> Result<Vec<Vec<u32>>> {
    if text_ids.dtype() != DType::U32 {
        bail!("text_ids: expected u32, got {:?}", text_ids.dtype());
    }
    let rows = text_ids.to_vec2::<u32>()?;
    if rows.len() != b || text_len.len() != b {
        bail!("text_ids has {} rows and text_len {} entries for a batch of {b}", rows.len(), text_len.len());
    }
    rows.into_iter()
        .zip(text_len)
        .enumerate()
        .map(|(i, (mut row, &len))| {
            if len > row.len() || len > cfg.max_text_len {
                bail!("sample {i}: text_len {len} exceeds text_ids width {} or max_text_len {}", row.len(), cfg.max_text_len);
            }
            row.truncate(len);
            if let Some(&id) = row.iter().find(|&&id| id as usize >= cfg.text_vocab_size) {
                bail!(
                    "sample {i}: text id {id} >= text_vocab_size {} (set model.text_vocab_size >= the tokenizer's vocab_size())",
                    cfg.text_vocab_size
                );
            }
            Ok(row)
        })
        .collect()
}

/// Action tokens [B, 7] as arrays, validated.
pub(crate) fn action_rows(actions: &Tensor, b: usize) -> Result<Vec<[u32; ACTION_DIMS]>> {
    if actions.dtype() != DType::U32 || actions.dims() != [b, ACTION_DIMS] {
        bail!("action_tokens: expected u32 [{b}, {ACTION_DIMS}], got {:?} {:?}", actions.dtype(), actions.dims());
    }
    actions
        .to_vec2::<u32>()?
        .into_iter()
        .map(|r| {
            if let Some(&t) = r.iter().find(|&&t| t as usize >= N_BINS) {
                bail!("action token {t} out of range 0..{N_BINS}");
            }
            let mut a = [0u32; ACTION_DIMS];
            a.copy_from_slice(&r);
            Ok(a)
        })
        .collect()
}

/// LM input ids [B, Lb + 1 + n_act] (row-major) for `[text | BOA | first n_act action tokens | pad]`,
/// where Lb is the longest text. Action bin k has id `text_vocab + k`, BOA `text_vocab + N_BINS`.
pub(crate) fn lm_input_ids(
    text: &[Vec<u32>],
    actions: Option<&[[u32; ACTION_DIMS]]>,
    n_act: usize,
    text_vocab: usize,
) -> (Vec<u32>, usize) {
    let lb = text.iter().map(Vec::len).max().unwrap_or(0);
    let width = lb + 1 + n_act;
    let boa = (text_vocab + N_BINS) as u32;
    let mut ids = Vec::with_capacity(text.len() * width);
    for (i, row) in text.iter().enumerate() {
        ids.extend_from_slice(row);
        ids.push(boa);
        if let Some(acts) = actions {
            ids.extend(acts[i][..n_act].iter().map(|&a| text_vocab as u32 + a));
        }
        ids.resize((i + 1) * width, 0);
    }
    (ids, width)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sequences_put_padding_after_the_action_tokens() {
        let text = vec![vec![5, 6, 7], vec![8]];
        let acts = [[0, 1, 2, 3, 4, 5, 6], [10, 11, 12, 13, 14, 15, 16]];
        let (ids, w) = lm_input_ids(&text, Some(&acts), 6, 100);
        assert_eq!(w, 3 + 1 + 6);
        assert_eq!(&ids[..w], &[5, 6, 7, 356, 100, 101, 102, 103, 104, 105]);
        assert_eq!(&ids[w..], &[8, 356, 110, 111, 112, 113, 114, 115, 0, 0]);
        let (ids, w) = lm_input_ids(&text, None, 0, 100);
        assert_eq!((ids, w), (vec![5, 6, 7, 356, 8, 356, 0, 0], 4));
    }

    #[test]
    fn text_rows_reject_bad_ids_and_lengths() {
        let cfg = VlaConfig { text_vocab_size: 10, ..VlaConfig::tiny() };
        let dev = candle_core::Device::Cpu;
        let ids = Tensor::new(&[[1u32, 2, 0], [3, 12, 0]], &dev).unwrap();
        assert_eq!(text_rows(&cfg, &ids, &[2, 1], 2).unwrap(), vec![vec![1, 2], vec![3]]);
        let e = text_rows(&cfg, &ids, &[2, 2], 2).unwrap_err().to_string();
        assert!(e.contains("text_vocab_size"), "{e}");
        assert!(text_rows(&cfg, &ids, &[4, 1], 2).is_err());
        assert!(text_rows(&cfg, &ids, &[1], 2).is_err());
    }

    #[test]
    fn action_rows_are_range_checked() {
        let dev = candle_core::Device::Cpu;
        let ok = Tensor::new(&[[0u32, 1, 2, 3, 4, 5, 255]], &dev).unwrap();
        assert_eq!(action_rows(&ok, 1).unwrap()[0][6], 255);
        let bad = Tensor::new(&[[0u32, 1, 2, 3, 4, 5, 256]], &dev).unwrap();
        assert!(action_rows(&bad, 1).is_err());
    }
}
