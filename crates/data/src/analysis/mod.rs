//! The paper's phase-wise failure analysis (§III-B, §III-D), the pure parts: what `vla eval`
//! measures and reports and what `vla augment` accepts a grafted approach by. No simulator, no
//! files.
//!
//! - [`phases`]: the approach-phase rule (when a rollout has reached the primary object's
//!   vicinity) and its per-step tracker. APA's acceptance (`crate::apa::acceptance`) ends every
//!   kept segment inside the same vicinity.
//! - [`stats`]: how a rollout ended ([`stats::Outcome`]), per-task phase counts, p_appr (Eq. 3),
//!   p_exec (Eq. 4), Wilson intervals, relative risk (Eq. 5) and its geometric mean (Eq. 6), and
//!   the intervals `vla report` judges by.
//! - [`groups`]: head and tail tasks of an evaluation (top 30% by training demos; Core tasks by
//!   the LIBERO-Core-LT counts).
//! - [`bootstrap`]: two-level (training seeds, then episodes) bootstrap intervals, so a verdict
//!   covers the spread between trainings of one recipe as well as the episodes.
pub mod bootstrap;
pub mod groups;
pub mod phases;
pub mod stats;
