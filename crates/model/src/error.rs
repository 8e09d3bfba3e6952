//! `ModelError`: the errors of this crate that are not plain Candle tensor errors
//! (configuration, tokenizer, checkpoint I/O and checkpoint/config mismatches).

use std::path::PathBuf;

/// Errors raised by the model crate outside of tensor arithmetic.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// A configuration field has a value the model cannot be built with.
    #[error("model config: field `{field}`: {msg}")]
    Config { field: &'static str, msg: String },

    /// `VlaConfig::preset` was given a name it does not know.
    #[error("unknown model preset `{0}` (known presets: tiny, small)")]
    UnknownPreset(String),

    /// The `tokenizers` library failed (training, encoding or (de)serialising).
    #[error("tokenizer: {0}")]
    Tokenizer(String),

    /// Reading or writing a checkpoint file failed.
    #[error("checkpoint {path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },

    /// The file is not a valid safetensors file.
    #[error("checkpoint {path}: not a readable safetensors file: {msg}")]
    Format { path: PathBuf, msg: String },

    /// A tensor of the model is missing from the checkpoint.
    #[error("checkpoint {path}: tensor `{tensor}` (shape {expected:?}) is missing from the file")]
    MissingTensor { path: PathBuf, tensor: String, expected: Vec<usize> },

    /// A tensor in the checkpoint has a different shape than the model's.
    #[error(
        "checkpoint {path}: tensor `{tensor}` has shape {found:?} in the file but {expected:?} in \
         the model (was the checkpoint written with another model config?)"
    )]
    ShapeMismatch { path: PathBuf, tensor: String, expected: Vec<usize>, found: Vec<usize> },

    /// The checkpoint holds tensors the model does not have.
    #[error("checkpoint {path}: tensors not in the model: {names:?}")]
    UnexpectedTensors { path: PathBuf, names: Vec<String> },

    /// A checkpoint tensor is stored in a dtype other than f32.
    #[error("checkpoint {path}: tensor `{tensor}` has dtype {dtype}, expected F32")]
    DType { path: PathBuf, tensor: String, dtype: String },

    /// A Candle error while moving checkpoint data into the model.
    #[error(transparent)]
    Candle(#[from] candle_core::Error),
}

/// Result alias for this crate's non-tensor operations.
pub type Result<T> = std::result::Result<T, ModelError>;
