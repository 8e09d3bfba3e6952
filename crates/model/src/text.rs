//! `TextTokenizer`: a word-level `tokenizers` tokenizer trained in-process on the instruction
//! strings (LIBERO instructions plus the paper's APA templates, §4), lowercased, split on
//! whitespace and punctuation (`\w+|[^\w\s]+`).
//!
//! Special ids: `[PAD]` = 0, `[UNK]` = 1. Padding and truncation to `max_len` are stored in the
//! tokenizer JSON, so `to_json` / `from_json` round-trip everything. The vocabulary is fixed at
//! pre-training time: fine-tuning instructions with words it lacks map them to `[UNK]` (the model's
//! text embedding has `text_vocab_size` rows, so retraining the tokenizer would invalidate a
//! checkpoint's embedding rows; keep the pre-training tokenizer.json).

use crate::error::{ModelError, Result};
use tokenizers::models::wordlevel::{WordLevel, WordLevelTrainer};
use tokenizers::models::TrainerWrapper;
use tokenizers::normalizers::utils::Lowercase;
use tokenizers::pre_tokenizers::whitespace::Whitespace;
use tokenizers::utils::padding::{PaddingDirection, PaddingParams, PaddingStrategy};
use tokenizers::utils::truncation::TruncationParams;
use tokenizers::{AddedToken, Tokenizer};

/// Padding token, id 0.
pub const PAD_TOKEN: &str = "[PAD]";
/// Unknown-word token, id 1.
pub const UNK_TOKEN: &str = "[UNK]";
/// Fixed encoded length used by `TextTokenizer::train`.
pub const DEFAULT_MAX_TEXT_LEN: usize = 32;

/// One encoded instruction.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct EncodedText {
    /// Token ids, right-padded with the pad id to exactly `max_len`.
    pub ids: Vec<u32>,
    /// Number of real (non-pad) tokens at the front of `ids`.
    pub len: usize,
    /// Whether the instruction had more than `max_len` tokens and was cut.
    pub truncated: bool,
}

/// Word-level instruction tokenizer with fixed-length padding.
#[derive(Clone)]
pub struct TextTokenizer {
    /// Carries padding/truncation so the JSON records `max_len`.
    inner: Tokenizer,
    /// The same tokenizer without padding/truncation, used by `encode`.
    raw: Tokenizer,
    max_len: usize,
    pad_id: u32,
    unk_id: u32,
}

fn tk_err(e: impl std::fmt::Display) -> ModelError {
    ModelError::Tokenizer(e.to_string())
}

impl TextTokenizer {
    /// Trains on the given instructions with `DEFAULT_MAX_TEXT_LEN`.
    pub fn train(instructions: &[String]) -> Result<Self> {
        Self::train_with_max_len(instructions, DEFAULT_MAX_TEXT_LEN)
    }

    /// Trains on the given instructions; every word seen becomes a vocabulary entry.
    pub fn train_with_max_len(instructions: &[String], max_len: usize) -> Result<Self> {
        if instructions.is_empty() {
            return Err(ModelError::Tokenizer("cannot train on zero instructions".into()));
        }
        if max_len == 0 {
            return Err(ModelError::Tokenizer("max_len must be > 0".into()));
        }
        let model = WordLevel::builder().unk_token(UNK_TOKEN.to_string()).build().map_err(tk_err)?;
        let mut tk = Tokenizer::new(model);
        tk.with_normalizer(Some(Lowercase)).map_err(tk_err)?;
        tk.with_pre_tokenizer(Some(Whitespace));
        let trainer = WordLevelTrainer::builder()
            .special_tokens(vec![AddedToken::from(PAD_TOKEN, true), AddedToken::from(UNK_TOKEN, true)])
            .show_progress(false)
            .vocab_size(usize::MAX)
            .build()
            .map_err(tk_err)?;
        let mut trainer = TrainerWrapper::from(trainer);
        tk.train(&mut trainer, instructions.iter()).map_err(tk_err)?;
        Self::from_tokenizer(tk, Some(max_len))
    }

    /// Wraps a trained tokenizer; `max_len` overrides (and installs) padding and truncation.
    fn from_tokenizer(mut tk: Tokenizer, max_len: Option<usize>) -> Result<Self> {
        let pad_id =
            tk.token_to_id(PAD_TOKEN).ok_or_else(|| ModelError::Tokenizer(format!("vocabulary has no {PAD_TOKEN}")))?;
        let unk_id =
            tk.token_to_id(UNK_TOKEN).ok_or_else(|| ModelError::Tokenizer(format!("vocabulary has no {UNK_TOKEN}")))?;
        let max_len = match max_len {
            Some(n) => n,
            None => match tk.get_padding().map(|p| &p.strategy) {
                Some(PaddingStrategy::Fixed(n)) => *n,
                _ => {
                    return Err(ModelError::Tokenizer(
                        "tokenizer JSON has no fixed-length padding (field `padding.strategy`)".into(),
                    ))
                }
            },
        };
        tk.with_padding(Some(PaddingParams {
            strategy: PaddingStrategy::Fixed(max_len),
            direction: PaddingDirection::Right,
            pad_to_multiple_of: None,
            pad_id,
            pad_type_id: 0,
            pad_token: PAD_TOKEN.to_string(),
        }));
        tk.with_truncation(Some(TruncationParams { max_length: max_len, ..Default::default() })).map_err(tk_err)?;
        let mut raw = tk.clone();
        raw.with_padding(None);
        raw.with_truncation(None).map_err(tk_err)?;
        Ok(Self { inner: tk, raw, max_len, pad_id, unk_id })
    }

    /// Encodes one instruction, padded/truncated to `max_len`.
    pub fn encode(&self, text: &str) -> Result<EncodedText> {
        let enc = self.raw.encode(text, false).map_err(tk_err)?;
        let mut ids = enc.get_ids().to_vec();
        let truncated = ids.len() > self.max_len;
        ids.truncate(self.max_len);
        let len = ids.len();
        ids.resize(self.max_len, self.pad_id);
        Ok(EncodedText { ids, len, truncated })
    }

    /// Words of the padded ids' first `len` tokens, joined by spaces (for logs).
    pub fn decode(&self, ids: &[u32]) -> Result<String> {
        self.inner.decode(ids, true).map_err(tk_err)
    }

    /// Serialises the whole tokenizer (vocab, normaliser, padding, truncation) as JSON.
    pub fn to_json(&self) -> Result<String> {
        self.inner.to_string(false).map_err(tk_err)
    }

    /// Parses a tokenizer written by `to_json`.
    pub fn from_json(json: &str) -> Result<Self> {
        let tk: Tokenizer = json.parse().map_err(tk_err)?;
        Self::from_tokenizer(tk, None)
    }

    /// Vocabulary size including `[PAD]` and `[UNK]`; the model's `text_vocab_size` must be >= it.
    pub fn vocab_size(&self) -> usize {
        self.inner.get_vocab_size(true)
    }

    /// Fixed encoded length.
    pub fn max_len(&self) -> usize {
        self.max_len
    }

    pub fn pad_id(&self) -> u32 {
        self.pad_id
    }

    pub fn unk_id(&self) -> u32 {
        self.unk_id
    }
}

impl std::fmt::Debug for TextTokenizer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TextTokenizer").field("vocab_size", &self.vocab_size()).field("max_len", &self.max_len).finish()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn corpus() -> Vec<String> {
        [
            "pick up the black bowl next to the plate and place it on the plate",
            "put the wine bottle on top of the cabinet",
            "approach the ketchup then pick up the ketchup and place it in the basket",
            "Pick up the alphabet soup and place it in the basket.",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect()
    }

    #[test]
    fn encodes_padded_with_length_and_special_ids() {
        let tk = TextTokenizer::train(&corpus()).unwrap();
        assert_eq!(tk.pad_id(), 0);
        assert_eq!(tk.unk_id(), 1);
        let e = tk.encode("put the wine bottle on top of the cabinet").unwrap();
        assert_eq!(e.ids.len(), DEFAULT_MAX_TEXT_LEN);
        assert_eq!(e.len, 9);
        assert!(!e.truncated);
        assert!(e.ids[..9].iter().all(|&i| i > 1));
        assert!(e.ids[9..].iter().all(|&i| i == 0));
        assert_eq!(tk.decode(&e.ids).unwrap(), "put the wine bottle on top of the cabinet");
    }

    #[test]
    fn lowercases_splits_punctuation_and_maps_unknown_words() {
        let tk = TextTokenizer::train(&corpus()).unwrap();
        let a = tk.encode("PICK up the Ketchup.").unwrap();
        let b = tk.encode("pick up the ketchup .").unwrap();
        assert_eq!(a, b);
        assert_eq!(a.len, 5);
        let u = tk.encode("pick up the cream cheese").unwrap();
        assert_eq!(u.len, 5);
        assert_eq!(&u.ids[3..5], &[1, 1]);
    }

    #[test]
    fn truncates_to_max_len() {
        let tk = TextTokenizer::train_with_max_len(&corpus(), 4).unwrap();
        let e = tk.encode("pick up the black bowl").unwrap();
        assert_eq!(e.ids.len(), 4);
        assert_eq!(e.len, 4);
        assert!(e.truncated);
    }

    #[test]
    fn json_round_trip_keeps_vocab_and_padding() {
        let tk = TextTokenizer::train_with_max_len(&corpus(), 20).unwrap();
        let back = TextTokenizer::from_json(&tk.to_json().unwrap()).unwrap();
        assert_eq!(back.vocab_size(), tk.vocab_size());
        assert_eq!(back.max_len(), 20);
        for s in corpus() {
            assert_eq!(back.encode(&s).unwrap(), tk.encode(&s).unwrap());
        }
        assert!(TextTokenizer::from_json("{not json").is_err());
    }

    #[test]
    fn vocab_counts_every_word_plus_specials() {
        let tk = TextTokenizer::train(&corpus()).unwrap();
        let mut words: Vec<String> = corpus()
            .iter()
            .flat_map(|s| {
                s.to_lowercase().replace('.', " . ").split_whitespace().map(str::to_string).collect::<Vec<_>>()
            })
            .collect();
        words.sort();
        words.dedup();
        assert_eq!(tk.vocab_size(), words.len() + 2);
    }
}
