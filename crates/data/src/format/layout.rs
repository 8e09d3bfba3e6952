//! The LIBERO / robomimic HDF5 layout as in-memory types, and the names of its objects.
//!
//! Layout (LIBERO `scripts/create_dataset.py`, robomimic's `data/demo_<i>` convention):
//!
//! ```text
//! data                      attrs: env_name, problem_info (JSON: problem_name, domain_name,
//!                                  language_instruction), bddl_file_name, bddl_file_content,
//!                                  env_args (JSON), macros_image_convention ("opengl"|"opencv"),
//!                                  num_demos (int), total (int, frames over all demos)
//! data/demo_<i>             attrs: num_samples (int = T), init_state (f64[D], the flattened
//!                                  MuJoCo state at t=0), model_file (MJCF xml string), + ours
//!   actions        [T,7] f64      states [T,D] f64     robot_states [T,9] f64
//!   rewards        [T]   u8       dones  [T]   u8
//!   obs/agentview_rgb   [T,H,W,3] u8     obs/eye_in_hand_rgb [T,H,W,3] u8 (optional for us)
//!   obs/gripper_states  [T,2] f64  obs/joint_states [T,7] f64  obs/ee_states [T,6] f64
//!   obs/ee_pos          [T,3] f64  obs/ee_ori       [T,3] f64  (= ee_states[:, :3] / [:, 3:])
//! ```
//!
//! LIBERO writes every float as f64 and rewards/dones as u8; readers also accept f32 floats
//! and any integer/float type for rewards/dones. Strings are h5py's variable-length UTF-8.
//!
//! Frames (`Image`) and their stored orientation (`ImageConvention`) are in `image.rs`.

use std::collections::BTreeMap;

use serde_json::Value;

pub use super::image::{Image, ImageConvention};

/// Object and attribute names of the layout.
pub mod names {
    pub const DATA: &str = "data";
    pub const DEMO_PREFIX: &str = "demo_";
    pub const OBS: &str = "obs";

    pub const ENV_NAME: &str = "env_name";
    pub const PROBLEM_INFO: &str = "problem_info";
    pub const BDDL_FILE_NAME: &str = "bddl_file_name";
    pub const BDDL_FILE_CONTENT: &str = "bddl_file_content";
    pub const ENV_ARGS: &str = "env_args";
    pub const IMAGE_CONVENTION: &str = "macros_image_convention";
    pub const NUM_DEMOS: &str = "num_demos";
    pub const TOTAL: &str = "total";

    pub const NUM_SAMPLES: &str = "num_samples";
    pub const INIT_STATE: &str = "init_state";
    pub const MODEL_FILE: &str = "model_file";

    pub const ACTIONS: &str = "actions";
    pub const STATES: &str = "states";
    pub const ROBOT_STATES: &str = "robot_states";
    pub const REWARDS: &str = "rewards";
    pub const DONES: &str = "dones";
    pub const AGENTVIEW: &str = "obs/agentview_rgb";
    pub const EYE_IN_HAND: &str = "obs/eye_in_hand_rgb";
    pub const GRIPPER_STATES: &str = "obs/gripper_states";
    pub const JOINT_STATES: &str = "obs/joint_states";
    pub const EE_STATES: &str = "obs/ee_states";
    pub const EE_POS: &str = "obs/ee_pos";
    pub const EE_ORI: &str = "obs/ee_ori";

    /// Marks a demo without simulator state (format/absent.rs); its value says where it came from.
    pub const SIM_STATE_ABSENT: &str = "sim_state_absent";

    /// Demo-group attributes of the official layout (everything else is `Demo::extra`).
    pub const DEMO_ATTRS: [&str; 3] = [NUM_SAMPLES, INIT_STATE, MODEL_FILE];

    /// `demo_<i>` group name.
    pub fn demo(i: usize) -> String {
        format!("{DEMO_PREFIX}{i}")
    }

    /// Parses `demo_<i>` into `i`; `None` for anything else.
    pub fn parse_demo(name: &str) -> Option<u64> {
        let digits = name.strip_prefix(DEMO_PREFIX)?;
        if digits.is_empty() || !digits.bytes().all(|b| b.is_ascii_digit()) {
            return None;
        }
        digits.parse().ok()
    }
}

/// Widths of the fixed-width per-step arrays.
pub const ACTION_DIM: usize = 7;
pub const ROBOT_STATE_DIM: usize = 9;
pub const GRIPPER_DIM: usize = 2;
pub const JOINT_DIM: usize = 7;
pub const EE_DIM: usize = 6;

/// A scalar or float-vector attribute of our own on a demo group (`source_seed`, ...).
#[derive(Debug, Clone, PartialEq)]
pub enum AttrValue {
    Int(i64),
    Float(f64),
    Bool(bool),
    Text(String),
    Floats(Vec<f64>),
}

/// Header of a per-task file: the attributes of group `data` minus the counts.
#[derive(Debug, Clone, PartialEq)]
pub struct DatasetHeader {
    pub env_name: String,
    /// JSON object with at least `language_instruction` (string) and `problem_name`.
    pub problem_info: Value,
    pub bddl_file_name: String,
    pub bddl_file_content: String,
    /// JSON object (`type`, `env_name`, `problem_name`, `bddl_file`, `env_kwargs` in LIBERO).
    pub env_args: Value,
    /// Orientation the file stores frames in; readers always return upright frames.
    pub image_convention: ImageConvention,
}

impl DatasetHeader {
    /// LIBERO's `problem_info` object.
    pub fn libero_problem_info(problem_name: &str, language_instruction: &str) -> Value {
        serde_json::json!({
            "problem_name": problem_name,
            "domain_name": "robosuite",
            "language_instruction": language_instruction,
        })
    }

    /// `problem_info.language_instruction`, if present and a string.
    pub fn language_instruction(&self) -> Option<&str> {
        self.problem_info.get("language_instruction")?.as_str()
    }

    /// `problem_info.problem_name`, if present and a string.
    pub fn problem_name(&self) -> Option<&str> {
        self.problem_info.get("problem_name")?.as_str()
    }

    /// What a writer refuses: a problem_info without a string language_instruction.
    pub fn check(&self) -> Result<(), String> {
        if !self.problem_info.is_object() {
            return Err("problem_info must be a JSON object".into());
        }
        if self.language_instruction().is_none() {
            return Err("problem_info has no string 'language_instruction'".into());
        }
        Ok(())
    }
}

/// One demonstration. Frames are upright; lengths of all per-step fields equal `len()`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Demo {
    pub actions: Vec<[f64; ACTION_DIM]>,
    /// Flattened MuJoCo states `[time, qpos, qvel]`, one row per step, all of one width D.
    pub states: Vec<Vec<f64>>,
    /// gripper qpos (2), eef pos (3), eef quat (4).
    pub robot_states: Vec<[f64; ROBOT_STATE_DIM]>,
    pub rewards: Vec<u8>,
    pub dones: Vec<u8>,
    pub agentview: Vec<Image>,
    pub eye_in_hand: Option<Vec<Image>>,
    pub gripper_states: Vec<[f64; GRIPPER_DIM]>,
    pub joint_states: Vec<[f64; JOINT_DIM]>,
    /// eef pos (3) + axis-angle (3); the writer derives `ee_pos` / `ee_ori` from it.
    pub ee_states: Vec<[f64; EE_DIM]>,
    /// Flattened MuJoCo state at t=0 (length D).
    pub init_state: Vec<f64>,
    /// MJCF xml of the scene.
    pub model_file: String,
    /// Our own demo-group attributes (`source_seed`, `flag_matches_official_init`, ...).
    pub extra: BTreeMap<String, AttrValue>,
}

impl Demo {
    /// Number of steps T (length of `actions`).
    pub fn len(&self) -> usize {
        self.actions.len()
    }

    pub fn is_empty(&self) -> bool {
        self.actions.is_empty()
    }

    /// Width D of `states` (0 when empty).
    pub fn state_dim(&self) -> usize {
        self.states.first().map_or(0, Vec::len)
    }

    /// (H, W) of the agentview frames (from the first frame).
    pub fn image_size(&self) -> Option<(usize, usize)> {
        self.agentview.first().map(|im| (im.h, im.w))
    }

    /// Checks what a writer needs: T >= 1, equal lengths, consistent widths and frame
    /// sizes, finite floats, no extra attribute shadowing an official one.
    pub fn check(&self) -> Result<(), String> {
        let t = self.len();
        if t == 0 {
            return Err("demo has no steps (actions is empty)".into());
        }
        let absent = self.extra.contains_key(names::SIM_STATE_ABSENT);
        let lens = [
            ("states", self.states.len()),
            ("robot_states", self.robot_states.len()),
            ("rewards", self.rewards.len()),
            ("dones", self.dones.len()),
            ("obs/agentview_rgb", self.agentview.len()),
            ("obs/gripper_states", self.gripper_states.len()),
            ("obs/joint_states", self.joint_states.len()),
            ("obs/ee_states", self.ee_states.len()),
        ];
        for (name, n) in lens {
            if absent && super::absent::ABSENT_FIELDS.contains(&name) {
                if n != 0 {
                    return Err(format!("{name} has {n} steps in a demo marked {}", names::SIM_STATE_ABSENT));
                }
            } else if n != t {
                return Err(format!("{name} has {n} steps but actions has {t}"));
            }
        }
        self.check_state_widths(absent)?;
        check_frames("obs/agentview_rgb", &self.agentview)?;
        if let Some(w) = &self.eye_in_hand {
            if w.len() != t {
                return Err(format!("obs/eye_in_hand_rgb has {} steps but actions has {t}", w.len()));
            }
            check_frames("obs/eye_in_hand_rgb", w)?;
        }
        check_finite("actions", self.actions.iter().flatten())?;
        check_finite("states", self.states.iter().flatten())?;
        check_finite("robot_states", self.robot_states.iter().flatten())?;
        check_finite("obs/gripper_states", self.gripper_states.iter().flatten())?;
        check_finite("obs/joint_states", self.joint_states.iter().flatten())?;
        check_finite("obs/ee_states", self.ee_states.iter().flatten())?;
        check_finite("init_state", self.init_state.iter())?;
        for k in self.extra.keys() {
            if names::DEMO_ATTRS.contains(&k.as_str()) || k.is_empty() {
                return Err(format!("extra attribute name '{k}' is reserved or empty"));
            }
        }
        Ok(())
    }

    /// States rows of one width D and an init state of length D; a demo without simulator
    /// state has neither.
    fn check_state_widths(&self, absent: bool) -> Result<(), String> {
        if absent {
            return match (self.init_state.is_empty(), self.model_file.is_empty()) {
                (true, true) => Ok(()),
                _ => Err(format!("init_state / model_file set in a demo marked {}", names::SIM_STATE_ABSENT)),
            };
        }
        let d = self.state_dim();
        if d == 0 {
            return Err("states rows are empty".into());
        }
        if let Some(r) = self.states.iter().position(|row| row.len() != d) {
            return Err(format!("states row {r} has width {} but row 0 has {d}", self.states[r].len()));
        }
        if self.init_state.len() != d {
            return Err(format!("init_state has length {} but states rows have width {d}", self.init_state.len()));
        }
        Ok(())
    }
}

fn check_frames(name: &str, frames: &[Image]) -> Result<(), String> {
    let Some(first) = frames.first() else { return Ok(()) };
    if first.h == 0 || first.w == 0 {
        return Err(format!("{name} frame 0 is {}x{}", first.h, first.w));
    }
    for (t, im) in frames.iter().enumerate() {
        if im.h != first.h || im.w != first.w || im.data.len() != im.h * im.w * 3 {
            return Err(format!(
                "{name} frame {t} is {}x{} with {} bytes; frame 0 is {}x{}",
                im.h,
                im.w,
                im.data.len(),
                first.h,
                first.w
            ));
        }
    }
    Ok(())
}

fn check_finite<'a>(name: &str, values: impl Iterator<Item = &'a f64>) -> Result<(), String> {
    for (i, v) in values.enumerate() {
        if !v.is_finite() {
            return Err(format!("{name} has non-finite value {v} at flat index {i}"));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn demo_names_parse_numerically() {
        assert_eq!(names::parse_demo("demo_10"), Some(10));
        assert_eq!(names::parse_demo("demo_0"), Some(0));
        assert_eq!(names::parse_demo("demo_"), None);
        assert_eq!(names::parse_demo("demo_1a"), None);
        assert_eq!(names::parse_demo("mask"), None);
        assert_eq!(names::demo(7), "demo_7");
    }

    #[test]
    fn header_check_needs_instruction() {
        let mut h = DatasetHeader {
            env_name: "e".into(),
            problem_info: DatasetHeader::libero_problem_info("p", "pick it up"),
            bddl_file_name: String::new(),
            bddl_file_content: String::new(),
            env_args: serde_json::json!({}),
            image_convention: ImageConvention::OpenCv,
        };
        assert!(h.check().is_ok());
        assert_eq!(h.language_instruction(), Some("pick it up"));
        assert_eq!(h.problem_name(), Some("p"));
        h.problem_info = serde_json::json!({"problem_name": "p"});
        assert!(h.check().unwrap_err().contains("language_instruction"));
    }

    fn tiny_demo(t: usize) -> Demo {
        Demo {
            actions: vec![[0.0; 7]; t],
            states: vec![vec![0.0; 4]; t],
            robot_states: vec![[0.0; 9]; t],
            rewards: vec![0; t],
            dones: vec![0; t],
            agentview: vec![Image::zeros(2, 2); t],
            eye_in_hand: None,
            gripper_states: vec![[0.0; 2]; t],
            joint_states: vec![[0.0; 7]; t],
            ee_states: vec![[0.0; 6]; t],
            init_state: vec![0.0; 4],
            model_file: "<mujoco/>".into(),
            extra: BTreeMap::new(),
        }
    }

    #[test]
    fn demo_check_catches_each_problem() {
        assert!(tiny_demo(3).check().is_ok());
        assert!(tiny_demo(0).check().unwrap_err().contains("no steps"));
        let mut d = tiny_demo(3);
        d.dones.pop();
        assert!(d.check().unwrap_err().contains("dones has 2 steps"));
        let mut d = tiny_demo(3);
        d.states[1].push(1.0);
        assert!(d.check().unwrap_err().contains("states row 1"));
        let mut d = tiny_demo(3);
        d.init_state.pop();
        assert!(d.check().unwrap_err().contains("init_state"));
        let mut d = tiny_demo(3);
        d.agentview[2] = Image::zeros(3, 2);
        assert!(d.check().unwrap_err().contains("frame 2"));
        let mut d = tiny_demo(3);
        d.actions[1][6] = f64::NAN;
        assert!(d.check().unwrap_err().contains("actions has non-finite"));
        let mut d = tiny_demo(3);
        d.extra.insert("model_file".into(), AttrValue::Int(1));
        assert!(d.check().unwrap_err().contains("reserved"));
        let mut d = tiny_demo(3);
        d.eye_in_hand = Some(vec![Image::zeros(2, 2); 2]);
        assert!(d.check().unwrap_err().contains("eye_in_hand"));
    }
}
