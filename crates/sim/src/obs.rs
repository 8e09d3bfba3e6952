//! Plain-Rust values that cross the bridge: options, reset modes, observations, poses and task info.
//! They are serde types so the worker protocol can carry them unchanged.
use serde::{Deserialize, Serialize};

/// How to open a LIBERO task.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct EnvOptions {
    /// Camera resolution (square), e.g. 128.
    pub image_size: usize,
    /// Also render the wrist (eye-in-hand) camera.
    pub wrist: bool,
    /// Reflections off, a camera-sized offscreen buffer without multisampling (and the geoms
    /// outside each camera's view left out, which keeps the pixels). About 3x faster per drawn
    /// frame but it changes the look (stove and table lose their reflections), so the default is
    /// the official look.
    pub fast_render: bool,
    /// Fast render and, on top of it, every light but the scene's first off (LIBERO's `light2`,
    /// behind the robot, adds little light). Faster still, a slightly different look again; a
    /// policy sees the profile its training data was drawn with (recorded like fast render).
    #[serde(default)]
    pub lean_render: bool,
    /// LIBERO's own hard reset in the default render mode: recompile the scene and its render
    /// context at every reset. Off (and always with fast render), the scene and context are kept
    /// across resets, which gives the same states and the same pixels
    /// (`tests/render_profiles.rs`) for a fraction of the reset's time; this is the reference
    /// path that equality is checked against.
    #[serde(default)]
    pub reference_render: bool,
    /// No-op steps `[0,0,0,0,0,0,-1]` after every reset; LIBERO's evaluation uses 10.
    pub settle_steps: usize,
    /// Use this BDDL file instead of the task's own (APA grafting builds edited scenes).
    pub bddl_override: Option<String>,
    /// Who runs the 25 substeps of a control step (controller and physics).
    #[serde(default)]
    pub sim_loop: SimLoop,
}

impl Default for EnvOptions {
    fn default() -> Self {
        Self {
            image_size: 128,
            wrist: false,
            fast_render: false,
            lean_render: false,
            reference_render: false,
            settle_steps: 10,
            bddl_override: None,
            sim_loop: SimLoop::default(),
        }
    }
}

/// Who runs a control step's inner loop: robosuite's Python (`env.step`, the reference), or
/// `control::step` in Rust, which computes the same OSC_POSE torques and calls libmujoco on
/// robosuite's own mjModel / mjData (`tests/sim_loop_equivalence.rs`: the same states within
/// round-off). Rendering, the BDDL goal check and the observations stay robosuite's either way.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "lowercase")]
pub enum SimLoop {
    #[default]
    Python,
    Rust,
}

impl SimLoop {
    pub fn name(self) -> &'static str {
        match self {
            Self::Python => "python",
            Self::Rust => "rust",
        }
    }
}

impl std::str::FromStr for SimLoop {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "python" => Ok(Self::Python),
            "rust" => Ok(Self::Rust),
            other => Err(format!("unknown sim loop {other:?}; expected rust or python")),
        }
    }
}

/// Where an episode starts.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub enum Reset {
    /// One of the task's official init states (0..49), held out for evaluation.
    Init(usize),
    /// An explicit flattened MuJoCo state `[time, qpos, qvel]` as LIBERO stores it.
    State(Vec<f64>),
    /// A fresh layout from LIBERO's own placement sampler, seeded.
    Sampled(u64),
    /// A fresh layout from LIBERO's placement sampler with every movable object's table region
    /// grown by `margin_m` metres on each side (at most [`MAX_LAYOUT_MARGIN_M`]), seeded: objects
    /// where LIBERO never puts them. `margin_m = 0` is [`Reset::Sampled`].
    Widened { seed: u64, margin_m: f64 },
}

/// The widest [`Reset::Widened`] margin (m): the bridge's `MAX_LAYOUT_MARGIN`, which refuses
/// more (beyond it regions reach the table's edge or the robot's base).
pub const MAX_LAYOUT_MARGIN_M: f64 = 0.25;

impl Reset {
    /// The sampled layout of `seed` under `margin_m` (0: LIBERO's own regions).
    pub fn sampled(seed: u64, margin_m: f64) -> Self {
        if margin_m > 0.0 {
            Self::Widened { seed, margin_m }
        } else {
            Self::Sampled(seed)
        }
    }
}

/// Whether a call's observation carries camera frames. `Skip` draws nothing but leaves the
/// simulation, the cameras' sampling clocks and so every later frame exactly as `Render` would:
/// use it where the pixels are not read (settle steps, a policy executing a queued chunk, state
/// probes). Pixels that are rendered are the same either way (`tests/frames_on_demand.rs`).
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq, Default)]
pub enum Frames {
    #[default]
    Render,
    Skip,
}

impl Frames {
    pub fn when(render: bool) -> Self {
        if render {
            Self::Render
        } else {
            Self::Skip
        }
    }
    pub fn render(self) -> bool {
        self == Self::Render
    }
}

/// One observation. Images are upright HxWx3 u8, row-major.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, Default)]
pub struct Observation {
    pub image_size: usize,
    /// The call was made with [`Frames::Skip`]: `agentview` is empty and `wrist` is `None`.
    #[serde(default)]
    pub frames_skipped: bool,
    #[serde(skip)]
    pub agentview: Vec<u8>,
    #[serde(skip)]
    pub wrist: Option<Vec<u8>>,
    pub ee_pos: [f64; 3],
    /// End-effector quaternion, xyzw (robosuite's observation convention).
    pub ee_quat: [f64; 4],
    /// End-effector orientation as an axis-angle vector (LIBERO's `ee_ori`).
    pub ee_axis_angle: [f64; 3],
    pub gripper_qpos: [f64; 2],
    pub joint_pos: [f64; 7],
}

impl Observation {
    /// `ee_states` as LIBERO's datasets store it: position then axis-angle.
    pub fn ee_state(&self) -> [f64; 6] {
        let p = self.ee_pos;
        let o = self.ee_axis_angle;
        [p[0], p[1], p[2], o[0], o[1], o[2]]
    }
    /// `robot_states` as LIBERO's datasets store it: gripper qpos, ee pos, ee quat.
    pub fn robot_state(&self) -> [f64; 9] {
        let (g, p, q) = (self.gripper_qpos, self.ee_pos, self.ee_quat);
        [g[0], g[1], p[0], p[1], p[2], q[0], q[1], q[2], q[3]]
    }
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct StepOutput {
    pub obs: Observation,
    pub reward: f64,
    pub done: bool,
}

/// World pose of an object, fixture or region site. Quaternion wxyz (MuJoCo's convention).
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq)]
pub struct Pose {
    pub pos: [f64; 3],
    pub quat_wxyz: [f64; 4],
}

/// An axis-aligned box around an object's collision geoms, as offsets from its origin along the
/// world axes (m), measured at the object's pose when asked ([`crate::Env::object_extent`]). The
/// approach-phase rule (`data::analysis::phases::ObjectBox`) measures distances to it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Extent {
    pub lo: [f64; 3],
    pub hi: [f64; 3],
}

/// MuJoCo joint types, as `mjtJoint` numbers them.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
pub enum JointKind {
    Free,
    Ball,
    Slide,
    Hinge,
}

impl JointKind {
    pub fn from_mujoco(t: i64) -> Option<Self> {
        match t {
            0 => Some(Self::Free),
            1 => Some(Self::Ball),
            2 => Some(Self::Slide),
            3 => Some(Self::Hinge),
            _ => None,
        }
    }
}

/// Where one joint lives in the flattened state `[time, qpos, qvel]`: qpos[qpos_addr..+nq] and
/// qvel[dof_addr..+nv].
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, Eq)]
pub struct JointSlot {
    pub name: String,
    pub kind: JointKind,
    pub qpos_addr: usize,
    pub nq: usize,
    pub dof_addr: usize,
    pub nv: usize,
    /// The body the joint moves.
    pub body: String,
}

/// A movable object or fixture of a LIBERO scene: its root body and its joints.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, Eq)]
pub struct SceneObject {
    pub name: String,
    pub root_body: String,
    pub joints: Vec<String>,
}

/// The joint layout of a scene plus its objects and fixtures (APA grafting maps states by name).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, Eq, Default)]
pub struct SceneLayout {
    pub joints: Vec<JointSlot>,
    pub objects: Vec<SceneObject>,
    pub fixtures: Vec<SceneObject>,
    /// Total qpos / qvel widths: the flattened state has 1 + nq + nv values.
    pub nq: usize,
    pub nv: usize,
}

impl SceneLayout {
    pub fn joint(&self, name: &str) -> Option<&JointSlot> {
        self.joints.iter().find(|j| j.name == name)
    }
    pub fn object(&self, name: &str) -> Option<&SceneObject> {
        self.objects.iter().find(|o| o.name == name)
    }
    /// Length of the flattened state of this scene.
    pub fn state_len(&self) -> usize {
        1 + self.nq + self.nv
    }
}

/// What LIBERO says about the opened task.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, Default)]
pub struct TaskInfo {
    pub suite: String,
    pub name: String,
    /// The benchmark's instruction (LIBERO's `task.language`, as in the paper's Table 1).
    pub language: String,
    /// The BDDL file's own `:language` line (stored as `language_instruction` in LIBERO datasets).
    pub bddl_language: String,
    pub problem_name: String,
    pub bddl_file: String,
    pub bddl_content: String,
    /// `env_args` JSON as LIBERO's datasets store it.
    pub env_args_json: String,
    /// LIBERO's `obj_of_interest`: the manipulated object first, then its target.
    pub obj_of_interest: Vec<String>,
    pub movable_objects: Vec<String>,
    pub fixtures: Vec<String>,
    pub regions: Vec<String>,
    pub num_init_states: usize,
    pub image_size: usize,
    pub wrist: bool,
}

impl TaskInfo {
    /// The task's primary (manipulated) object.
    pub fn primary_object(&self) -> Option<&str> {
        self.obj_of_interest.first().map(String::as_str)
    }
    /// The object or region the primary object goes to.
    pub fn target(&self) -> Option<&str> {
        self.obj_of_interest.get(1).map(String::as_str)
    }
}

/// Checks a policy action: 7 finite values. Values outside [-1, 1] are clamped, as robosuite's
/// controller would do anyway.
pub fn validate_action(a: &[f32]) -> Result<[f64; 7], crate::SimError> {
    if a.len() != 7 {
        return Err(crate::SimError::Invalid(format!(
            "action has {} values; LIBERO's OSC_POSE controller takes 7 (dx, dy, dz, droll, dpitch, dyaw, gripper)",
            a.len()
        )));
    }
    let mut out = [0.0f64; 7];
    for (i, v) in a.iter().enumerate() {
        if !v.is_finite() {
            return Err(crate::SimError::Invalid(format!("action[{i}] is {v}; actions must be finite")));
        }
        out[i] = f64::from(v.clamp(-1.0, 1.0));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn action_validation() {
        assert!(validate_action(&[0.0; 6]).is_err());
        assert!(validate_action(&[0.0, 0.0, f32::NAN, 0.0, 0.0, 0.0, 1.0]).is_err());
        assert!(validate_action(&[0.0, 0.0, f32::INFINITY, 0.0, 0.0, 0.0, 1.0]).is_err());
        let a = validate_action(&[2.0, -3.0, 0.5, 0.0, 0.0, 0.0, 1.0]).unwrap();
        assert_eq!(a[0], 1.0);
        assert_eq!(a[1], -1.0);
        assert_eq!(a[2], 0.5);
    }
}
