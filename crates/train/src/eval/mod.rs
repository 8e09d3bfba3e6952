//! Closed-loop evaluation in LIBERO and the paper's phase-wise failure analysis (§III-D).
//!
//! - [`plan`]: which episodes run (official init states by a seeded permutation, step limits).
//! - [`policy`], [`vla_policy`]: what acts — the trained VLA, the scripted experts, zero actions.
//! - [`chunking`]: how the VLA's predicted action chunks are executed (horizon H, or ACT ensembling).
//! - [`rollout`]: one episode under the LIBERO protocol, with the approach tracker of
//!   `data::analysis::phases`.
//! - [`runner`]: episodes in parallel simulator worker processes, resumable via [`record`].
//! - [`summary`]: per-task and head/tail figures (Eq. 3-4, Wilson CIs) by the pure statistics of
//!   `data::analysis::stats`; [`groups`]: where an evaluated checkpoint's head/tail counts come from.
//! - [`compare`]: relative risk per phase (Eq. 5) and its geometric mean (Eq. 6), Fig. 1.
//! - [`plot`], [`grouped`], [`video`]: PNG bar charts (one or several series per task) and GIF rollouts.
//! - [`driver`]: one evaluation end to end on an output directory (what `vla eval` runs).
//! - [`shard`]: `vla eval --shard i/N` (every N-th episode of the plan) and the merge of the shards.
//! - [`selection`]: checkpoint selection by sampled-layout rollouts (`vla select`): rows, best, table.
pub mod chunking;
pub mod compare;
pub mod driver;
pub mod error;
pub mod grouped;
pub mod groups;
pub mod plan;
pub mod plot;
pub mod policy;
pub mod record;
pub mod rollout;
pub mod runner;
pub mod selection;
pub mod sensitivity;
pub mod shard;
pub mod summary;
mod summary_markdown;
pub mod video;
pub mod vla_policy;

pub use driver::{evaluate, read_summary, EvalSettings, Evaluated};
pub use error::{EvalError, Result};
