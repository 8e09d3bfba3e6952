//! Errors of policy loading and inference. Bad input (a missing or malformed file of the policy
//! directory, an observation of the wrong shape, a NaN state) names the file or the field.
use std::path::PathBuf;
use thiserror::Error;

#[derive(Debug, Error)]
pub enum PolicyError {
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    /// A file of the policy directory that does not parse.
    #[error("{path}: {message}")]
    Parse { path: PathBuf, message: String },
    /// An execution plan that cannot run (a horizon out of range, conflicting options).
    #[error("{0}")]
    Plan(String),
    /// The policy could not be built or failed to produce an action.
    #[error("policy: {0}")]
    Policy(String),
    /// An observation the policy cannot take (a missing key, a wrong shape, a non-finite value).
    #[error("observation: {0}")]
    Input(String),
    /// Weights whose sha256 differs from the one their directory recorded when it was written.
    #[error(
        "{weights}: sha256 {actual} does not match weights_sha256 {expected} recorded in {record}; \
         the weights changed after they were written (refusing to load them)"
    )]
    WeightsMismatch { weights: PathBuf, record: PathBuf, actual: String, expected: String },
    #[error("model: {0}")]
    Model(#[from] candle_core::Error),
}

pub type Result<T> = std::result::Result<T, PolicyError>;
