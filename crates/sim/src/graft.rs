//! APA Step 2, tail-to-head object grafting in LIBERO (paper §IV, "Tail to Head Object Grafting").
//!
//! A grafted scene is the head task's scene with its primary object removed and the tail task's
//! primary object added, built by editing the head task's BDDL text ([`bddl::graft_bddl`]) and
//! opening it with `EnvOptions::bddl_override`. A head demo's init state is carried into the
//! grafted scene by joint name ([`state::map_state_by_joint_name`]: swapping one free-joint object
//! for another keeps the state length but changes the joint order), the tail object's free joint
//! goes to the head object's initial x, y with the height and orientation of the grafted scene's
//! own placement of it, and the fixture poses LIBERO sampled into the model when the head demo was
//! recorded are read back from the demo's stored MJCF ([`mjcf::body_pose_in_mjcf`]) — they are
//! not part of the flattened state. [`live`] drives a scene through these steps and replays a
//! head segment, re-rendering every frame.
pub mod bddl;
pub mod live;
pub mod mjcf;
pub mod state;

pub use bddl::{graft_bddl, init_region_yaw, rename_word, BddlGraft, GRAFT_REGION};
pub use live::{replay, start_graft, GraftSource, GraftStart, Replay};
pub use mjcf::body_pose_in_mjcf;
pub use state::{free_joint_pose, map_state_by_joint_name, object_free_joint, set_free_joint};

use thiserror::Error;

#[derive(Debug, Error, PartialEq)]
pub enum GraftError {
    #[error("BDDL: {0}")]
    Bddl(String),
    #[error("state mapping: {0}")]
    State(String),
    #[error("MJCF: {0}")]
    Mjcf(String),
}

impl From<GraftError> for crate::SimError {
    fn from(e: GraftError) -> Self {
        crate::SimError::Invalid(e.to_string())
    }
}

pub type GraftResult<T> = std::result::Result<T, GraftError>;
