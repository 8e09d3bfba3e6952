//! Demos without simulator state: what a LIBERO HDF5 file converted from a LeRobot dataset
//! (`vla convert --from lerobot`) holds. LeRobot keeps actions, the 8-d proprio and the camera
//! frames, not MuJoCo states, joint positions, rewards / dones, the init state or the scene
//! MJCF; rather than filling those with made-up values, such a demo group carries the
//! [`names::SIM_STATE_ABSENT`] attribute (saying where the demo came from) and leaves them out.
//!
//! Training reads such files like any other (actions, `ee_states`, `gripper_states`, frames).
//! Everything that needs the simulator state (APA's `vla augment` and the replays behind it,
//! which restore `init_state` / `states` in MuJoCo) gets an error naming the file, the demo and
//! the attribute from the reader instead of a missing-dataset error.

use super::attrs;
use super::error::{FormatError, Result};
use super::layout::{names, AttrValue};
use super::reader::DatasetReader;

/// The per-step fields a demo marked [`names::SIM_STATE_ABSENT`] leaves out.
pub const ABSENT_FIELDS: [&str; 5] =
    [names::STATES, names::ROBOT_STATES, names::REWARDS, names::DONES, names::JOINT_STATES];

impl DatasetReader {
    /// Where demo `i` came from when it has no simulator state (its
    /// [`names::SIM_STATE_ABSENT`] attribute); `None` for a demo with the full layout.
    pub fn sim_state_absent(&self, i: usize) -> Result<Option<String>> {
        let g = self.demo_group(i)?;
        let gname = format!("{}/{}", names::DATA, self.demo_names().get(i).copied().unwrap_or("?"));
        let has = g
            .attr_names()
            .map_err(|e| FormatError::hdf5(self.path(), &gname, e))?
            .iter()
            .any(|n| n == names::SIM_STATE_ABSENT);
        if !has {
            return Ok(None);
        }
        Ok(Some(match attrs::read_attr_value(self.path(), g, &gname, names::SIM_STATE_ABSENT)? {
            Some(AttrValue::Text(t)) => t,
            _ => String::new(),
        }))
    }

    /// Refuses to read `what` of demo `i` when the demo has no simulator state.
    pub(super) fn require_sim_state(&self, i: usize, what: &str) -> Result<()> {
        match self.sim_state_absent(i)? {
            None => Ok(()),
            Some(from) => Err(FormatError::invalid_input(
                self.path(),
                &format!("{}/{}", names::DATA, self.demo_names().get(i).copied().unwrap_or("?")),
                format!(
                    "has no {what}: the demo carries no simulator state (attribute {}: {from}); APA \
                     (`vla augment`) and replays need demos recorded in the simulator (`vla datagen`, \
                     LIBERO's HDF5 release)",
                    names::SIM_STATE_ABSENT
                ),
            )),
        }
    }
}
