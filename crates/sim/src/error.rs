//! Errors of the simulator bridge. Python exceptions arrive here with their formatted traceback, so
//! a failure inside LIBERO reads like a Python error, not like an opaque pyo3 value.
use thiserror::Error;

#[derive(Debug, Error)]
pub enum SimError {
    /// The project's venv or one of its packages is missing.
    #[error(
        "{0}\nRun scripts/setup.sh to create the project's Python environment (or set VLA_VENV to an existing venv)."
    )]
    Setup(String),
    /// An exception raised by LIBERO / robosuite / MuJoCo, with its Python traceback.
    #[error("python error in {context}: {message}")]
    Python { context: String, message: String },
    /// Input the caller got wrong (a bad action, an out-of-range init index, an unknown task).
    #[error("{0}")]
    Invalid(String),
    /// A worker process died or broke the protocol.
    #[error("sim worker {worker}: {message}")]
    Worker { worker: usize, message: String },
    #[error("i/o error: {0}")]
    Io(#[from] std::io::Error),
    #[error("protocol error: {0}")]
    Protocol(String),
}

pub type Result<T> = std::result::Result<T, SimError>;
