//! `Batch`, the training input, and the assembly of the LM token sequence.
//!
//! Each sample's LM sequence is `[prefix | text[..len] | BOA | slots | pad ..]` (the layout of
//! `sequence.rs`): its real tokens are contiguous from position 0 and padding comes only after
//! them, so under the causal mask no real token ever attends to padding and the result is
//! independent of how much padding there is (tested). Hidden states at positions
//! `prefix + len + j` predict action token j. Sequences are cut to the longest text in the batch,
//! not to the tokenizer's `max_len`.

use crate::config::VlaConfig;
use crate::sequence::{SequenceLayout, ACTION_DIM, N_BINS, PROPRIO_DIM};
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
    /// Action tokens, u32 [B, chunk * 7], each < 256: column `k * 7 + j` is dimension j of the
    /// k-th action of the chunk (k = 0 is the action at the observed frame).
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

/// Action tokens [B, S] (S = `chunk * 7`) as rows, validated.
pub(crate) fn action_rows(cfg: &VlaConfig, actions: &Tensor, b: usize) -> Result<Vec<Vec<u32>>> {
    let s = cfg.action_tokens();
    if actions.dtype() != DType::U32 || actions.dims() != [b, s] {
        bail!(
            "action_tokens: expected u32 [{b}, {s}] (chunk {} x {ACTION_DIM}), got {:?} {:?}",
            cfg.chunk,
            actions.dtype(),
            actions.dims()
        );
    }
    let rows = actions.to_vec2::<u32>()?;
    if let Some(&t) = rows.iter().flatten().find(|&&t| t as usize >= N_BINS) {
        bail!("action token {t} out of range 0..{N_BINS}");
    }
    Ok(rows)
}

/// LM input ids [B, W] (row-major) for `[text | BOA | slot inputs | pad]` of every sample (see
/// `SequenceLayout::input_ids`), padded to the longest; returns the ids and W.
pub(crate) fn lm_input_ids(
    layout: &SequenceLayout,
    text: &[Vec<u32>],
    actions: Option<&[Vec<u32>]>,
) -> (Vec<u32>, usize) {
    let rows: Vec<Vec<u32>> =
        text.iter().enumerate().map(|(i, t)| layout.input_ids(t, actions.map(|a| &a[i][..])).collect()).collect();
    let width = rows.iter().map(Vec::len).max().unwrap_or(0);
    let mut ids = Vec::with_capacity(text.len() * width);
    for row in rows {
        ids.extend_from_slice(&row);
        ids.resize(ids.len() + width - row.len(), 0);
    }
    (ids, width)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sequences_put_padding_after_the_action_tokens() {
        let layout = SequenceLayout::of(&VlaConfig { text_vocab_size: 100, ..VlaConfig::tiny() });
        let text = vec![vec![5, 6, 7], vec![8]];
        let acts = vec![vec![0, 1, 2, 3, 4, 5, 6], vec![10, 11, 12, 13, 14, 15, 16]];
        let (ids, w) = lm_input_ids(&layout, &text, Some(&acts));
        assert_eq!(w, 3 + 1 + 6);
        assert_eq!(&ids[..w], &[5, 6, 7, 356, 100, 101, 102, 103, 104, 105]);
        assert_eq!(&ids[w..], &[8, 356, 110, 111, 112, 113, 114, 115, 0, 0]);
        let (ids, w) = lm_input_ids(&layout, &text, None);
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
    fn action_rows_are_range_and_shape_checked() {
        let dev = candle_core::Device::Cpu;
        let cfg = VlaConfig::tiny();
        let ok = Tensor::new(&[[0u32, 1, 2, 3, 4, 5, 255]], &dev).unwrap();
        assert_eq!(action_rows(&cfg, &ok, 1).unwrap()[0][6], 255);
        let bad = Tensor::new(&[[0u32, 1, 2, 3, 4, 5, 256]], &dev).unwrap();
        assert!(action_rows(&cfg, &bad, 1).is_err());
        let chunked = VlaConfig { chunk: 2, ..VlaConfig::tiny() };
        let e = action_rows(&chunked, &ok, 1).unwrap_err().to_string();
        assert!(e.contains("[1, 14]"), "{e}");
    }
}
