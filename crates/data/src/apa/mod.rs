//! Approaching-Phase Augmentation (paper §IV), the pure parts; the simulator side is
//! `sim::graft` and the command is `vla augment` (crates/train/src/cmd/augment.rs).
//!
//! - [`segmentation`] — Step 1: the target-approaching segment of a head demo ends where the
//!   gripper starts closing.
//! - [`pairing`] — which head demos form the pool and which segment each tail task grafts next.
//! - [`acceptance`] — whether a grafted rollout is kept: it must end near the grafted object and
//!   not have disturbed it (or be cut before it did).
//! - [`contact_sheet`] — a picture of grafted demos beside their source frames.
//!
//! Step 3's instruction templates live in `crate::instruction`.
pub mod acceptance;
pub mod contact_sheet;
pub mod pairing;
pub mod segmentation;

pub use acceptance::{earliest, first_deviation, first_disturbance, judge, DisturbanceRule, DropReason, Verdict};
pub use pairing::{candidate_order, select_head_pool};
pub use segmentation::{approach_end, CutRule};

/// Errors of the APA data logic; each names the demo or parameter at fault.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ApaError {
    #[error("{demo}: {reason}")]
    Segment { demo: String, reason: String },
    #[error("invalid {name}: {reason}")]
    Parameter { name: &'static str, reason: String },
}

pub type Result<T> = std::result::Result<T, ApaError>;
