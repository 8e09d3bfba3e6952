//! `FormatError`: everything that can go wrong reading, writing or validating a LIBERO /
//! robomimic HDF5 file. Every message names the file and, where there is one, the HDF5
//! object (`data/demo_3/actions`) or attribute (`data@num_demos`), so a user can find the
//! offending field with `h5ls` / `h5dump` directly.

use std::fmt;
use std::path::{Path, PathBuf};

/// Result alias of the format module.
pub type Result<T> = std::result::Result<T, FormatError>;

/// Displays a path the way our messages want it (lossy, no quotes).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FilePath(pub PathBuf);

impl fmt::Display for FilePath {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.0.display())
    }
}

impl From<&Path> for FilePath {
    fn from(p: &Path) -> Self {
        Self(p.to_path_buf())
    }
}

#[derive(Debug, Clone, thiserror::Error)]
pub enum FormatError {
    /// Filesystem failure (open, rename, fsync, directory listing).
    #[error("{path}: {detail}")]
    Io { path: FilePath, detail: String },

    /// The file exists but HDF5 cannot open it: truncated, not HDF5, or corrupt superblock.
    #[error("{path}: not a readable HDF5 file (truncated, corrupt or not HDF5): {detail}")]
    NotHdf5 { path: FilePath, detail: String },

    /// An HDF5 library call failed on a named object.
    #[error("{object} in {path}: HDF5 error: {detail}")]
    Hdf5 { path: FilePath, object: String, detail: String },

    /// A required group, dataset or attribute is absent.
    #[error("{object} in {path}: missing required {kind}")]
    Missing { path: FilePath, object: String, kind: &'static str },

    /// A dataset or attribute has the wrong shape.
    #[error("{object} in {path}: expected shape {expected}, found {found}")]
    Shape { path: FilePath, object: String, expected: String, found: String },

    /// A dataset or attribute has a datatype we cannot read as what the layout says.
    #[error("{object} in {path}: expected dtype {expected}, found {found}")]
    Dtype { path: FilePath, object: String, expected: String, found: String },

    /// NaN or infinity in a float dataset or attribute.
    #[error("{object} in {path}: non-finite value {value} at {at}")]
    NonFinite { path: FilePath, object: String, value: f64, at: String },

    /// Values that disagree with each other (num_demos vs. groups, T across datasets, ...).
    #[error("{object} in {path}: {detail}")]
    Inconsistent { path: FilePath, object: String, detail: String },

    /// An attribute whose value cannot be parsed (bad JSON, unknown image convention, ...).
    #[error("{object} in {path}: invalid value: {detail}")]
    BadValue { path: FilePath, object: String, detail: String },

    /// A demo index or frame index past the end.
    #[error("{object} in {path}: index {index} out of range (len {len})")]
    OutOfRange { path: FilePath, object: String, index: usize, len: usize },

    /// An in-memory `Demo` / `DatasetHeader` handed to a writer is malformed.
    #[error("cannot write {object} to {path}: {detail}")]
    InvalidInput { path: FilePath, object: String, detail: String },
}

impl FormatError {
    /// The file the error is about.
    pub fn path(&self) -> &Path {
        match self {
            Self::Io { path, .. }
            | Self::NotHdf5 { path, .. }
            | Self::Hdf5 { path, .. }
            | Self::Missing { path, .. }
            | Self::Shape { path, .. }
            | Self::Dtype { path, .. }
            | Self::NonFinite { path, .. }
            | Self::Inconsistent { path, .. }
            | Self::BadValue { path, .. }
            | Self::OutOfRange { path, .. }
            | Self::InvalidInput { path, .. } => &path.0,
        }
    }

    pub(crate) fn io(path: &Path, e: std::io::Error) -> Self {
        Self::Io { path: path.into(), detail: e.to_string() }
    }

    pub(crate) fn hdf5(path: &Path, object: &str, e: hdf5::Error) -> Self {
        Self::Hdf5 { path: path.into(), object: object.to_string(), detail: e.to_string() }
    }

    pub(crate) fn missing(path: &Path, object: &str, kind: &'static str) -> Self {
        Self::Missing { path: path.into(), object: object.to_string(), kind }
    }

    pub(crate) fn inconsistent(path: &Path, object: &str, detail: impl Into<String>) -> Self {
        Self::Inconsistent { path: path.into(), object: object.to_string(), detail: detail.into() }
    }

    pub(crate) fn bad_value(path: &Path, object: &str, detail: impl Into<String>) -> Self {
        Self::BadValue { path: path.into(), object: object.to_string(), detail: detail.into() }
    }

    pub(crate) fn invalid_input(path: &Path, object: &str, detail: impl Into<String>) -> Self {
        Self::InvalidInput { path: path.into(), object: object.to_string(), detail: detail.into() }
    }
}

/// Formats a shape like `[120,6]`.
pub(crate) fn shape_str(shape: &[usize]) -> String {
    let parts: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    format!("[{}]", parts.join(","))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shape_message_names_file_and_dataset() {
        let e = FormatError::Shape {
            path: Path::new("/x/y.hdf5").into(),
            object: "data/demo_3/actions".into(),
            expected: "[T,7]".into(),
            found: shape_str(&[120, 6]),
        };
        assert_eq!(e.to_string(), "data/demo_3/actions in /x/y.hdf5: expected shape [T,7], found [120,6]");
        assert_eq!(e.path(), Path::new("/x/y.hdf5"));
    }

    #[test]
    fn error_is_send_sync() {
        fn check<T: Send + Sync + 'static>() {}
        check::<FormatError>();
    }
}
