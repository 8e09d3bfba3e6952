//! The LIBERO simulator bridge: the only crate of the workspace that links Python.
//!
//! - [`python`]: the embedded interpreter (venv discovery, `MUJOCO_GL=egl`, tracebacks).
//! - [`control`]: a control step's inner loop in Rust (OSC_POSE, gripper, libmujoco substeps),
//!   equal to robosuite's within round-off ([`SimLoop`]).
//! - [`env`]: the [`Env`] trait and [`LocalEnv`], one LIBERO scene in this process.
//! - [`worker`]: `vla sim-worker` subprocesses speaking a framed protocol, and [`RemoteEnv`], so
//!   that several scenes step at once (rendering is geometry-bound and does not scale with threads).
//! - [`pool`]: N worker threads serving a list of jobs in their scenes (task affinity, reopening in
//!   place, job time limits, replacing dead workers, results in job order, progress).
//! - [`expert`]: scripted experts (waypoint state machines over live poses) for LIBERO tasks.
//! - [`graft`]: APA object grafting (paper §IV Step 2): BDDL edits, state mapping by joint name.
pub mod control;
pub mod env;
pub mod error;
pub mod expert;
pub mod graft;
pub mod obs;
pub mod pool;
pub mod python;
pub mod worker;

pub use env::{list_tasks, Env, LocalEnv};
pub use error::{Result, SimError};
pub use obs::{
    EnvOptions, Extent, Frames, JointKind, JointSlot, Observation, Pose, Reset, SceneLayout, SceneObject, SimLoop,
    StepOutput, TaskInfo, MAX_LAYOUT_MARGIN_M,
};
pub use pool::{Finished, InProcess, Pool, Processes, Scene, Seat};
pub use worker::{serve_stdio, RemoteEnv};
