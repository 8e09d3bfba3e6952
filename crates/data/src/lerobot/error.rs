//! Errors of the LeRobot dataset reader and writer. Every variant names the file (and, where it
//! applies, the column or field) so a user can tell which part of a dataset is at fault.

use std::path::{Path, PathBuf};

pub type Result<T> = std::result::Result<T, LeRobotError>;

#[derive(Debug, thiserror::Error)]
pub enum LeRobotError {
    /// A file could not be opened, read or written.
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },

    /// A file the dataset's metadata points at does not exist.
    #[error("{path}: missing ({what})")]
    Missing { path: PathBuf, what: String },

    /// `meta/info.json` (or another JSON file) is not what LeRobot writes.
    #[error("{path}: {field}: {reason}")]
    Field { path: PathBuf, field: String, reason: String },

    /// A codebase version this reader does not read.
    #[error("{path}: codebase_version '{found}' is not supported: this reader reads LeRobot v3.0 datasets; {hint}")]
    Version { path: PathBuf, found: String, hint: String },

    /// A parquet file that cannot be decoded (truncated, not parquet, wrong column types).
    #[error("{path}: {reason}")]
    Parquet { path: PathBuf, reason: String },

    /// A column that is absent or has another type than expected.
    #[error("{path}: column '{column}': {reason}")]
    Column { path: PathBuf, column: String, reason: String },

    /// An MP4 file that cannot be demuxed or decoded.
    #[error("{path}: {reason}")]
    Video { path: PathBuf, reason: String },

    /// A PNG / JPEG frame inside a parquet file that cannot be decoded.
    #[error("{path}: {column} row {row}: {reason}")]
    Frame { path: PathBuf, column: String, row: usize, reason: String },

    /// The dataset is consistent but cannot serve what was asked (an episode, a camera, a task).
    #[error("{path}: {reason}")]
    Unsupported { path: PathBuf, reason: String },
}

impl LeRobotError {
    pub fn io(path: &Path, source: std::io::Error) -> Self {
        Self::Io { path: path.into(), source }
    }
    pub fn field(path: &Path, field: impl Into<String>, reason: impl Into<String>) -> Self {
        Self::Field { path: path.into(), field: field.into(), reason: reason.into() }
    }
    pub fn parquet(path: &Path, reason: impl std::fmt::Display) -> Self {
        Self::Parquet { path: path.into(), reason: reason.to_string() }
    }
    pub fn column(path: &Path, column: &str, reason: impl Into<String>) -> Self {
        Self::Column { path: path.into(), column: column.into(), reason: reason.into() }
    }
    pub fn video(path: &Path, reason: impl Into<String>) -> Self {
        Self::Video { path: path.into(), reason: reason.into() }
    }
    pub fn unsupported(path: &Path, reason: impl Into<String>) -> Self {
        Self::Unsupported { path: path.into(), reason: reason.into() }
    }
}
