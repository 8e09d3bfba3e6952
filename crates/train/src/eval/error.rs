//! Errors of closed-loop evaluation. Bad input (a malformed `episodes.jsonl` line, an `eval.json`
//! from another program, an output directory written under other settings) names the file and
//! the field; simulator and model errors keep their own messages.
use std::path::PathBuf;
use thiserror::Error;

#[derive(Debug, Error)]
pub enum EvalError {
    /// Not a `#[source]`: the message holds it once (a chain would print the OS error twice).
    #[error("{path}: {error}")]
    Io { path: PathBuf, error: std::io::Error },
    /// A line of a JSON-lines file or a JSON file that does not parse.
    #[error("{path}{}: {message}", line.map(|l| format!(" line {l}")).unwrap_or_default())]
    Parse { path: PathBuf, line: Option<usize>, message: String },
    /// The output directory holds episodes of a differently configured evaluation.
    #[error("{path}: {field} was {before} when these episodes were recorded, now {now}; use another --out (or delete the directory) to evaluate with other settings")]
    Mismatch { path: PathBuf, field: String, before: String, now: String },
    /// A plan that cannot run (no tasks, too many episodes, bad seeds or step limit).
    #[error("{0}")]
    Plan(String),
    /// The policy could not be built or failed to produce an action.
    #[error("policy: {0}")]
    Policy(String),
    #[error(transparent)]
    Sim(#[from] sim::SimError),
    #[error("model: {0}")]
    Model(#[from] candle_core::Error),
    #[error("plot {path}: {message}")]
    Plot { path: PathBuf, message: String },
}

impl EvalError {
    pub fn io(path: impl Into<PathBuf>) -> impl FnOnce(std::io::Error) -> Self {
        let path = path.into();
        move |error| Self::Io { path, error }
    }

    /// Whether the simulator worker should be replaced after this error: anything but a
    /// rejected input (an out-of-range init state, a malformed action) may have left the
    /// scene or the process in an unknown state.
    pub fn needs_fresh_worker(&self) -> bool {
        !matches!(self, Self::Sim(sim::SimError::Invalid(_)) | Self::Policy(_) | Self::Model(_))
    }
}

/// Loading and inference errors keep their kind: a bad execution plan stays a plan error, a
/// policy or model failure stays one (so the runner keeps its worker, `needs_fresh_worker`).
impl From<policy::PolicyError> for EvalError {
    fn from(e: policy::PolicyError) -> Self {
        match e {
            policy::PolicyError::Io { path, source } => Self::Io { path, error: source },
            policy::PolicyError::Parse { path, message } => Self::Parse { path, line: None, message },
            policy::PolicyError::Plan(m) => Self::Plan(m),
            policy::PolicyError::Model(e) => Self::Model(e),
            e @ (policy::PolicyError::Input(_) | policy::PolicyError::WeightsMismatch { .. }) => {
                Self::Policy(e.to_string())
            }
            policy::PolicyError::Policy(m) => Self::Policy(m),
        }
    }
}

pub type Result<T> = std::result::Result<T, EvalError>;
