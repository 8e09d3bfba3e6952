//! A grafted episode in a live scene (paper §IV Step 2): start the grafted scene from a head
//! demo's init state and fixture layout with the tail object where the head object stood, then
//! replay the head segment's actions open loop. Every frame is rendered by the simulator (the
//! scene really holds the tail object; nothing is pasted into images).
use super::mjcf::body_pose_in_mjcf;
use super::state::{free_joint_pose, map_state_by_joint_name, object_free_joint, set_free_joint};
use crate::env::Env;
use crate::error::{Result, SimError};
use crate::obs::{Observation, Pose, Reset, SceneLayout};

/// The gripper-open no-op LIBERO settles scenes with.
const NOOP: [f32; 7] = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0];
/// A placement whose object tips over by more than this while settling is resampled (rad).
pub const MAX_SETTLE_TILT: f64 = 0.25;
/// Sampled resets tried for a placement that does not tip over.
pub const PLACEMENT_TRIES: u64 = 8;

/// Angle between the z axes of two orientations (wxyz).
pub fn tilt_between(a: [f64; 4], b: [f64; 4]) -> f64 {
    let up = |q: [f64; 4]| {
        let [w, x, y, z] = q;
        [2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y)]
    };
    let (u, v) = (up(a), up(b));
    let n = |p: [f64; 3]| (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt().max(1e-12);
    ((u[0] * v[0] + u[1] * v[1] + u[2] * v[2]) / (n(u) * n(v))).clamp(-1.0, 1.0).acos()
}

/// What a graft takes from the head demo and its scene.
#[derive(Debug, Clone, Copy)]
pub struct GraftSource<'a> {
    /// Layout of the head task's own scene (where `init_state` was recorded).
    pub head_layout: &'a SceneLayout,
    /// The head task's primary object (removed in the grafted scene).
    pub head_object: &'a str,
    pub init_state: &'a [f64],
    /// The head demo's stored MJCF (`model_file`), for the fixture poses of its episode.
    pub model_xml: &'a str,
}

/// The grafted scene at the start of the replay.
#[derive(Debug, Clone)]
pub struct GraftStart {
    pub obs: Observation,
    /// The flattened state the replay starts from (the demo's `init_state`).
    pub state: Vec<f64>,
    /// Where the tail object was put: the head object's x, y; z and orientation of the grafted
    /// scene's own (settled) placement of it.
    pub tail_pose: Pose,
    /// The head object's initial pose in the head demo.
    pub head_pose: Pose,
    pub fixture_poses: Vec<(String, Pose)>,
    /// Sampled resets it took to get a placement that settled without tipping over.
    pub placement_tries: u64,
}

/// Starts a grafted episode in `env`, which must be the grafted scene (opened with the grafted
/// BDDL and `settle_steps = 0`) with `layout` its [`Env::scene_layout`]:
/// 1. a sampled reset, then `settle` no-op steps, so the tail object comes to rest where LIBERO's
///    sampler put it on the head object's support (its height and orientation are kept; a
///    placement that tips over by more than [`MAX_SETTLE_TILT`] is resampled);
/// 2. the head demo's init state mapped into this scene by joint name;
/// 3. the tail object moved to the head object's initial x, y, at rest;
/// 4. the fixture poses of the head demo's episode written into the model; then the state is set.
///
/// The settle steps leave the gripper command saturated open, as in the recorded demos.
pub fn start_graft(
    env: &mut dyn Env,
    layout: &SceneLayout,
    src: &GraftSource<'_>,
    tail_instance: &str,
    seed: u64,
    settle: usize,
) -> Result<GraftStart> {
    let tail_joint = object_free_joint(layout, tail_instance)?;
    let mut found = None;
    for k in 0..PLACEMENT_TRIES {
        env.reset(&Reset::Sampled(seed.wrapping_add(k.wrapping_mul(0x9E37_79B9_7F4A_7C15))))?;
        let sampled = free_joint_pose(layout, &env.get_state()?, tail_joint)?;
        for _ in 0..settle {
            env.step(&NOOP)?;
        }
        let placed = env.get_state()?;
        let pose = free_joint_pose(layout, &placed, tail_joint)?;
        if tilt_between(sampled.quat_wxyz, pose.quat_wxyz) <= MAX_SETTLE_TILT {
            found = Some((placed, pose, k + 1));
            break;
        }
    }
    let Some((placed, placed_pose, placement_tries)) = found else {
        return Err(SimError::Invalid(format!(
            "{tail_instance} tipped over while settling in {PLACEMENT_TRIES} sampled placements"
        )));
    };
    let head_joint = object_free_joint(src.head_layout, src.head_object)?;
    let head_pose = free_joint_pose(src.head_layout, src.init_state, head_joint)?;
    let drop: Vec<&str> = src
        .head_layout
        .object(src.head_object)
        .map(|o| o.joints.iter().map(String::as_str).collect())
        .unwrap_or_default();
    let keep: Vec<&str> =
        layout.object(tail_instance).map(|o| o.joints.iter().map(String::as_str).collect()).unwrap_or_default();
    let mut state = map_state_by_joint_name(src.head_layout, src.init_state, layout, &placed, &keep, &drop)?;
    let tail_pose =
        Pose { pos: [head_pose.pos[0], head_pose.pos[1], placed_pose.pos[2]], quat_wxyz: placed_pose.quat_wxyz };
    set_free_joint(layout, &mut state, tail_joint, &tail_pose)?;
    let fixture_poses = layout
        .fixtures
        .iter()
        .map(|f| Ok((f.root_body.clone(), body_pose_in_mjcf(src.model_xml, &f.root_body)?)))
        .collect::<Result<Vec<_>>>()?;
    env.set_body_poses(&fixture_poses)?;
    let obs = env.set_state(&state)?;
    Ok(GraftStart { obs, state, tail_pose, head_pose, fixture_poses, placement_tries })
}

/// An open-loop replay: `obs[t]` is the observation before action t (and `obs[len]` the one after
/// the last action), `states[t]` the flattened state before action t, `object_pos[t]` the tracked
/// object's position at `obs[t]`.
#[derive(Debug, Clone, Default)]
pub struct Replay {
    pub obs: Vec<Observation>,
    pub states: Vec<Vec<f64>>,
    pub object_pos: Vec<[f64; 3]>,
}

impl Replay {
    pub fn len(&self) -> usize {
        self.states.len()
    }
    pub fn is_empty(&self) -> bool {
        self.states.is_empty()
    }
    pub fn ee_pos(&self) -> Vec<[f64; 3]> {
        self.obs.iter().map(|o| o.ee_pos).collect()
    }
}

/// Replays `actions` from `start` (the observation the scene is in), tracking `object`.
pub fn replay(env: &mut dyn Env, start: Observation, actions: &[[f32; 7]], object: &str) -> Result<Replay> {
    let mut r = Replay { obs: vec![start], object_pos: vec![env.object_pose(object)?.pos], ..Default::default() };
    for a in actions {
        r.states.push(env.get_state()?);
        let out = env.step(a)?;
        r.obs.push(out.obs);
        r.object_pos.push(env.object_pose(object)?.pos);
    }
    Ok(r)
}

#[cfg(test)]
mod tests {
    use super::tilt_between;

    #[test]
    fn tilt_of_yaw_is_zero_and_of_a_topple_is_a_right_angle() {
        let yaw = [0.0, 0.0, 0.0, 1.0]; // 180 degrees about z
        assert!(tilt_between([1.0, 0.0, 0.0, 0.0], yaw) < 1e-12);
        let h = std::f64::consts::FRAC_1_SQRT_2;
        let side = [h, h, 0.0, 0.0]; // 90 degrees about x
        assert!((tilt_between([1.0, 0.0, 0.0, 0.0], side) - std::f64::consts::FRAC_PI_2).abs() < 1e-9);
        assert!((tilt_between(yaw, side) - std::f64::consts::FRAC_PI_2).abs() < 1e-9);
    }
}
