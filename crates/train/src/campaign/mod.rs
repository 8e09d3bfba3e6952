//! Experiment campaigns: a whole set of the paper's experiments as data (`configs/campaign/`),
//! expanded into a graph of steps — datagen → augment → train → select → eval (sharded or not)
//! → compare → report — each one run of an existing `vla` program with its existing flags.
//! A step whose outputs are complete is skipped, so a campaign resumes after any stop, on any
//! machine that has the outputs; every attempt's wall time and machine go to the campaign's
//! `timings.jsonl` (the format `vla report --timings` reads). `vla campaign run` executes the
//! plan here, step after step, or on a Ray cluster (`--ray`, `cmd/campaign/ray.rs`).
//!
//! This module is the plan only, no process is started here: [`spec`] (the file), [`expand`]
//! (the steps), [`complete`] (is a step's output complete), [`estimate`] (the compute left) and
//! [`machine`] (the label every timings line carries), [`restore`] (committed evaluations
//! standing for runs) and [`overrides`] (`--set` on the file).
pub mod complete;
pub mod estimate;
mod evals;
pub mod expand;
pub mod machine;
pub mod overrides;
mod report_step;
pub mod restore;
pub mod spec;

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum CampaignError {
    #[error("{}: {error}", path.display())]
    Io { path: PathBuf, error: std::io::Error },
    #[error("{}: {message}", path.display())]
    Spec { path: PathBuf, message: String },
    #[error("{0}")]
    Plan(String),
}

pub type Result<T> = std::result::Result<T, CampaignError>;

pub use expand::{expand, Grow, Plan, RunPaths, Step, StepKind};
pub use spec::Spec;
