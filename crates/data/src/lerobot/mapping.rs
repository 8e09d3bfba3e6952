//! Which LeRobot features feed which of our inputs, as a small table with defaults that fit the
//! published LIBERO datasets, overridable per run (`[data.lerobot]` in a training config).
//!
//! | ours | LeRobot feature (first present wins) |
//! |---|---|
//! | agentview frame | `observation.images.image`, `observation.images.agentview_image`, `observation.images.agentview` |
//! | wrist frame | `observation.images.image2`, `observation.images.wrist_image`, `observation.images.eye_in_hand_image`, `observation.images.wrist` |
//! | proprio (8) | `observation.state`: eef position (3), eef axis-angle (3), gripper finger qpos (2) |
//! | action (7) | `action`: OSC_POSE delta position (3), delta rotation (3), gripper (-1 open, +1 close) |
//!
//! The state layout is the one openpi's LIBERO conversion writes (`robot0_eef_pos`,
//! `quat2axisangle(robot0_eef_quat)`, `robot0_gripper_qpos`; `lerobot/libero` and
//! `HuggingFaceVLA/libero` come from it), and exactly our proprio layout (`ee_states` then
//! `gripper_states`), so no reordering happens; the feature's `names` label the angles
//! roll/pitch/yaw, but the values are axis-angle.
//!
//! Orientation: those datasets store frames rotated 180 degrees from robosuite's raw renders
//! (openpi's and LeRobot's LIBERO clients rotate the live render by 180 degrees before the
//! policy sees it, to match). That is this project's upright convention (`format::image`), so
//! frames are used as stored. A dataset holding raw renders sets `rotate_180 = true`.

use serde::{Deserialize, Serialize};

use super::info::Info;

pub const AGENTVIEW_KEYS: [&str; 3] =
    ["observation.images.image", "observation.images.agentview_image", "observation.images.agentview"];
pub const WRIST_KEYS: [&str; 4] = [
    "observation.images.image2",
    "observation.images.wrist_image",
    "observation.images.eye_in_hand_image",
    "observation.images.wrist",
];
pub const STATE_KEY: &str = "observation.state";
pub const ACTION_KEY: &str = "action";
/// Widths of the state and action features the mapping needs.
pub const STATE_DIM: usize = 8;
pub const ACTION_DIM: usize = 7;

/// Overrides of the table above (`[data.lerobot]`); empty fields take the defaults.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Mapping {
    /// Feature of the agentview (third-person) camera.
    pub agentview: Option<String>,
    /// Feature of the wrist camera; `""` means none.
    pub wrist: Option<String>,
    /// Feature holding the 8-d proprio state.
    pub state: Option<String>,
    /// Feature holding the 7-d action.
    pub action: Option<String>,
    /// Rotate frames by 180 degrees on read (datasets of raw robosuite renders).
    pub rotate_180: bool,
}

/// The mapping resolved against one dataset's features.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Resolved {
    pub agentview: String,
    pub wrist: Option<String>,
    pub state: String,
    pub action: String,
    pub rotate_180: bool,
}

impl Mapping {
    /// Resolves the mapping against `info`'s features; the error says which feature is missing
    /// or has the wrong shape and lists the dataset's features.
    pub fn resolve(&self, info: &Info) -> Result<Resolved, String> {
        let list = || info.features.keys().cloned().collect::<Vec<_>>().join(", ");
        let visual = |k: &str| info.feature(k).is_some_and(|f| f.is_visual());
        let agentview = match &self.agentview {
            Some(k) if visual(k) => k.clone(),
            Some(k) => {
                return Err(format!(
                    "data.lerobot.agentview = '{k}' is not an image or video feature (features: {})",
                    list()
                ))
            }
            None => AGENTVIEW_KEYS.iter().find(|k| visual(k)).map(|k| k.to_string()).ok_or_else(|| {
                format!(
                    "no agentview camera among {AGENTVIEW_KEYS:?}; name it with data.lerobot.agentview (features: {})",
                    list()
                )
            })?,
        };
        let wrist = match &self.wrist {
            Some(k) if k.is_empty() => None,
            Some(k) if visual(k) => Some(k.clone()),
            Some(k) => {
                return Err(format!(
                    "data.lerobot.wrist = '{k}' is not an image or video feature (features: {})",
                    list()
                ))
            }
            None => WRIST_KEYS.iter().find(|k| visual(k)).map(|k| k.to_string()),
        };
        let vector = |field: &str, given: &Option<String>, default: &str, dim: usize| -> Result<String, String> {
            let k = given.clone().unwrap_or_else(|| default.to_string());
            match info.feature(&k) {
                Some(f) if f.width() == dim && !f.is_visual() => Ok(k),
                Some(f) => Err(format!("feature '{k}' has shape {:?}, {field} needs {dim} values", f.shape)),
                None => Err(format!(
                    "no feature '{k}' for the {field}; name it with data.lerobot.{field} (features: {})",
                    list()
                )),
            }
        };
        Ok(Resolved {
            agentview,
            wrist,
            state: vector("state", &self.state, STATE_KEY, STATE_DIM)?,
            action: vector("action", &self.action, ACTION_KEY, ACTION_DIM)?,
            rotate_180: self.rotate_180,
        })
    }
}
