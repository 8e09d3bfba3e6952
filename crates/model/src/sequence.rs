//! The sequence contract: the one definition of the LM token layout and of the action and
//! proprio widths, used by the layer graph (`graph/vla.rs`, `batch.rs`), the training engine
//! (`engine/pass.rs`, `engine/tail.rs`), decoding and, through the crate root, the trainer and
//! the evaluation.
//!
//! One sample's LM sequence is
//!
//! ```text
//! [agentview patches | wrist patches? | proprio? | text[..len] | BOA | slot 1 .. slot S-1]
//!  <------------------- prefix ------------------>                 S = chunk * ACTION_DIM
//! ```
//!
//! The hidden state at row `prefix + len + s` (s = 0 is BOA) predicts action token s, which is
//! dimension `s % 7` of the `s / 7`-th action of the chunk (paper §III-A's 7-DoF action; the
//! chunk of K future actions follows ACT / OpenVLA-OFT). What the S-1 slots after BOA take as
//! input depends on the decoding mode:
//!
//! - **parallel** (OFT-style): learned query embeddings, one per slot, extra rows at the end of
//!   the LM embedding table. Nothing is teacher-forced, so inference is one forward pass and
//!   the loss at training is exactly what inference sees. Attention stays causal: slot s sees
//!   the prefix, the text and slots < s.
//! - **autoregressive** (miniVLA / OpenVLA): the previous action token, teacher-forced in
//!   training and decoded one by one with a KV cache. With `chunk = 1` this is the paper's
//!   single-step policy head.
//!
//! Padding only ever follows a sample's real tokens (see `batch.rs`).

use crate::config::VlaConfig;

/// Floats per action: delta position 3, delta rotation 3, gripper 1.
pub const ACTION_DIM: usize = 7;
/// Proprioception floats per sample: end-effector position 3 + axis-angle 3 + gripper qpos 2.
pub const PROPRIO_DIM: usize = 8;
/// Bins per action dimension (OpenVLA's 256-way discretisation).
pub const N_BINS: usize = 256;

/// The token layout of one model configuration.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SequenceLayout {
    /// Patch tokens per camera image.
    pub patches_per_image: usize,
    /// 1 (agentview) or 2 (agentview + wrist).
    pub cameras: usize,
    /// One proprio token after the images.
    pub proprio: bool,
    /// Actions per chunk (K).
    pub chunk: usize,
    /// Learned query slots after BOA instead of teacher-forced action tokens.
    pub parallel: bool,
    /// Rows of the text part of the token embedding.
    pub text_vocab: usize,
}

impl SequenceLayout {
    pub fn of(cfg: &VlaConfig) -> Self {
        Self {
            patches_per_image: cfg.patches_per_image(),
            cameras: cfg.num_cameras(),
            proprio: cfg.use_proprio,
            chunk: cfg.chunk,
            parallel: cfg.parallel_decoding,
            text_vocab: cfg.text_vocab_size,
        }
    }

    /// Image tokens of all cameras.
    pub fn image_tokens(&self) -> usize {
        self.patches_per_image * self.cameras
    }

    /// Row of the proprio token within the sequence, when there is one.
    pub fn proprio_row(&self) -> Option<usize> {
        self.proprio.then(|| self.image_tokens())
    }

    /// Tokens before the text.
    pub fn prefix_len(&self) -> usize {
        self.image_tokens() + usize::from(self.proprio)
    }

    /// Action tokens per sample: S = chunk * 7.
    pub fn action_tokens(&self) -> usize {
        self.chunk * ACTION_DIM
    }

    /// LM token id of action bin `bin`.
    pub fn action_id(&self, bin: u32) -> u32 {
        (self.text_vocab as u32) + bin
    }

    /// LM token id of BOA (begin of action), the input at the row that predicts token 0.
    pub fn boa_id(&self) -> u32 {
        (self.text_vocab + N_BINS) as u32
    }

    /// LM token id of query slot `s` (1 ..= S-1) in parallel decoding.
    pub fn query_id(&self, s: usize) -> u32 {
        debug_assert!(s >= 1 && s < self.action_tokens());
        (self.text_vocab + N_BINS + s) as u32
    }

    /// Rows of the LM token embedding: text, action bins, BOA, then the S-1 query slots when
    /// decoding in parallel.
    pub fn lm_vocab_size(&self) -> usize {
        self.text_vocab + N_BINS + 1 + if self.parallel { self.action_tokens() - 1 } else { 0 }
    }

    /// Length of one sample's sequence (no padding).
    pub fn seq_len(&self, text_len: usize) -> usize {
        self.prefix_len() + text_len + self.action_tokens()
    }

    /// Row of a sample's sequence whose hidden state predicts action token 0 (the BOA row); the
    /// S action rows are this one and the S-1 after it, the last S rows of the sequence.
    pub fn first_action_row(&self, text_len: usize) -> usize {
        self.prefix_len() + text_len
    }

    /// Input token ids after the prefix: `text | BOA | S-1 slot inputs`. `actions` (S target
    /// tokens) is needed for the autoregressive layout's teacher forcing; with `None` only the
    /// `text | BOA` part of an autoregressive sequence is produced (the decoding prompt).
    pub fn input_ids<'a>(&'a self, text: &'a [u32], actions: Option<&'a [u32]>) -> impl Iterator<Item = u32> + 'a {
        let s = self.action_tokens();
        let slots: Box<dyn Iterator<Item = u32> + 'a> = match (self.parallel, actions) {
            (true, _) => Box::new((1..s).map(move |k| self.query_id(k))),
            (false, Some(a)) => Box::new(a[..s - 1].iter().map(move |&t| self.action_id(t))),
            (false, None) => Box::new(std::iter::empty()),
        };
        text.iter().copied().chain(std::iter::once(self.boa_id())).chain(slots)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn layout(parallel: bool, chunk: usize) -> SequenceLayout {
        SequenceLayout { patches_per_image: 4, cameras: 2, proprio: true, chunk, parallel, text_vocab: 10 }
    }

    #[test]
    fn prefix_rows_and_ids() {
        let l = layout(true, 2);
        assert_eq!((l.image_tokens(), l.proprio_row(), l.prefix_len()), (8, Some(8), 9));
        assert_eq!(l.action_tokens(), 14);
        assert_eq!(l.seq_len(3), 9 + 3 + 14);
        assert_eq!(l.first_action_row(3), 12);
        assert_eq!(l.boa_id(), 266);
        assert_eq!(l.query_id(1), 267);
        assert_eq!(l.lm_vocab_size(), 10 + 256 + 1 + 13);
        assert_eq!(layout(false, 2).lm_vocab_size(), 267);
    }

    #[test]
    fn parallel_slots_ignore_the_targets() {
        let l = layout(true, 1);
        let ids: Vec<u32> = l.input_ids(&[3, 4], None).collect();
        assert_eq!(ids, vec![3, 4, 266, 267, 268, 269, 270, 271, 272]);
        let acts = [9u32; 7];
        assert_eq!(l.input_ids(&[3, 4], Some(&acts)).collect::<Vec<_>>(), ids);
    }

    #[test]
    fn autoregressive_slots_are_the_previous_targets() {
        let l = layout(false, 1);
        let acts = [0u32, 1, 2, 3, 4, 5, 6];
        let ids: Vec<u32> = l.input_ids(&[3], Some(&acts)).collect();
        assert_eq!(ids, vec![3, 266, 10, 11, 12, 13, 14, 15]);
        assert_eq!(l.input_ids(&[3], None).collect::<Vec<_>>(), vec![3, 266]);
    }
}
