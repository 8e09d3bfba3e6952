//! Errors of the pure dataset logic: task registry, dataset construction, sampling
//! streams, normalization statistics and instruction formatting.
//!
//! The HDF5 reader/writer has its own `FormatError` (in `format/`); this enum covers
//! everything a user can get wrong in a task set, a count preset, a saved run file or
//! an instruction string. Every variant names the offending input.

use std::path::PathBuf;

/// Result alias for this module family.
pub type Result<T> = std::result::Result<T, DataError>;

#[derive(Debug, thiserror::Error)]
pub enum DataError {
    /// A task name that is not in the registry.
    #[error("unknown task '{name}': expected a LIBERO task name or 'suite/name' from the registry (see data::tasks)")]
    UnknownTask { name: String },

    /// A task of a perturbed suite that varies no registered task.
    #[error("'{name}' cannot be evaluated as a variant of a task a policy trained on: {reason}")]
    Unlinked { name: String, reason: String },

    /// A bare task name that matches tasks in more than one suite.
    #[error("task name '{name}' is ambiguous ({candidates}); write it as 'suite/name'")]
    AmbiguousTask { name: String, candidates: String },

    /// A 1-based LIBERO-Core index out of range.
    #[error("LIBERO-Core task index {index} out of range: expected 1..={n}")]
    CoreIndex { index: usize, n: usize },

    /// A task-set string that cannot be parsed.
    #[error("task set '{spec}': {reason}")]
    TaskSet { spec: String, reason: String },

    /// A count preset or explicit count list that cannot be parsed or applied.
    #[error("demo counts '{spec}': {reason}")]
    Counts { spec: String, reason: String },

    /// A task has fewer demonstrations than the construction asks for.
    #[error("task '{task}': {requested} demonstrations requested but only {available} available")]
    NotEnoughDemos { task: String, requested: usize, available: usize },

    /// A numeric parameter outside its valid range.
    #[error("invalid {name} = {value}: {reason}")]
    InvalidParameter { name: &'static str, value: String, reason: String },

    /// Bad demo entries handed to a sampling stream.
    #[error("sampling stream: {reason}")]
    Stream { reason: String },

    /// The run asks for the wrist camera but a demo of its training set has no wrist frames.
    #[error("{path}: {dataset} is missing, but the model uses the wrist camera (model.use_wrist = true); record it with `vla datagen` (on by default) or set model.use_wrist = false")]
    MissingWrist { path: PathBuf, dataset: String },

    /// A saved stream state that belongs to a different stream configuration.
    #[error("cannot resume sampling stream: saved state has fingerprint {saved:016x} but this stream (entries, sampling, seed) has {current:016x}")]
    ResumeMismatch { saved: u64, current: u64 },

    /// Bad action data given to the normalization statistics.
    #[error("normalization statistics, {source_name}: {reason}")]
    Stats { source_name: String, reason: String },

    /// An instruction outside the grammar the APA formatter understands.
    #[error("cannot parse instruction '{instruction}': {reason}")]
    Instruction { instruction: String, reason: String },

    /// A LIBERO object instance / category name that cannot be turned into words.
    #[error("invalid LIBERO object name '{name}': {reason}")]
    ObjectName { name: String, reason: String },

    /// Filesystem error on a run file.
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },

    /// JSON (de)serialization error on a run file.
    #[error("{path}: invalid JSON: {source}")]
    Json {
        path: PathBuf,
        #[source]
        source: serde_json::Error,
    },
}
