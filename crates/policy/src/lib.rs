//! The trained policy outside the simulator: everything between a policy directory (a
//! checkpoint `ckpt-<step>/` or a `vla export` directory) and the actions it executes, with no
//! Python and no LIBERO, so `vla eval` (through `train`), `vla serve` and the Python package
//! (`python/`, a pyo3 extension that must not embed an interpreter) run the same code.
//!
//! - [`inference`]: the model, tokenizer and action / proprio statistics; one observation's
//!   frames and proprio to a chunk of K actions, preprocessed exactly as in training.
//! - [`chunking`]: how chunks are executed (horizon H, ACT temporal ensembling, sticky gripper).
//! - [`files`]: reading a policy directory (and the run config's preprocessing keys).
//! - [`observation`]: LIBERO's observation keys (`agentview_image`, `robot0_eef_quat`, ...)
//!   checked and turned into the model's inputs (image orientation, quaternion to axis-angle).
//! - [`session`]: a loaded policy with its execution and one episode's executor.
//! - [`weights`]: the weights' sha256 checked against the one their directory recorded.
pub mod chunking;
pub mod error;
pub mod files;
pub mod inference;
pub mod observation;
pub mod session;
pub mod weights;

pub use chunking::{Action, Execution, Executor};
pub use error::{PolicyError, Result};
pub use inference::{prepare_frame, Frames, Policy, Prompt};
pub use observation::{LiberoObservation, Orientation};
pub use session::Session;
