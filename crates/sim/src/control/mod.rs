//! A control step's inner loop in Rust (`SimLoop::Rust`): robosuite's OSC_POSE controller and
//! the Panda gripper's command (`osc`), the observable sampling clocks (`clock`), the libmujoco
//! calls (`mujoco`) and the step that ties them to robosuite's own simulation (`step`).
//!
//! Why: robosuite spends ~13 of a step's ~16 ms (no cameras) in Python around 25 `mj_step`
//! calls that take ~3 ms; the same substeps from Rust leave the physics. The Python loop stays
//! the reference (`SimLoop::Python`), and `tests/sim_loop_equivalence.rs` holds the two equal.
pub mod clock;
pub mod mujoco;
pub mod osc;
pub mod step;
