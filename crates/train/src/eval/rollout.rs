//! One closed-loop episode under the LIBERO protocol: reset to an official init state, or for
//! `vla select` to a freshly sampled layout that is no look-alike of an official one (the bridge
//! then runs the 10 settle no-op steps), then up to `max_steps` policy steps; the episode is a
//! success as soon as the environment reports `done` (LIBERO's `done` is its BDDL goal check,
//! `_check_success()`, after every step) and stops there, as LIBERO's evaluation does.
//!
//! Every step the end-effector position and the primary object's pose feed the
//! [`ApproachTracker`], which splits a failure into the paper's two phases (§III-D).
use super::error::{EvalError, Result};
use super::plan::{layout_seed, MAX_LAYOUT_ATTEMPTS};
use super::policy::EpisodePolicy;
use crate::layouts::{distance_to_official, object_xy, Layout, OFFICIAL_TOLERANCE_M};
use data::analysis::phases::{ApproachRule, ApproachTracker, ObjectBox};
use data::analysis::stats::Outcome;
use sim::Observation;
use sim::{Env, Frames, Reset};
use std::time::Instant;

/// What one episode did.
#[derive(Debug, Clone, Default)]
pub struct Rollout {
    pub success: bool,
    pub steps: usize,
    pub approach_step: Option<usize>,
    /// The gripper's smallest distance (m) to the primary object's box while it stood still
    /// (`ApproachTracker::closest`), and the step it first moved: the approach outcome under any
    /// other margin.
    pub approach_closest_m: Option<f64>,
    pub object_moved_step: Option<usize>,
    pub grasp_step: Option<usize>,
    /// Time inside the policy, every step (forward passes plus the steps served from a chunk).
    pub policy_s: f64,
    pub env_s: f64,
    /// Forward passes, when the policy counts them (a chunk serves several steps).
    pub queries: Option<usize>,
    /// The `Reset::Sampled` seed of a sampled-layout episode.
    pub layout_seed: Option<u64>,
    /// Agentview frames (render size, upright) when recording: the first observation, then one
    /// every `frame_stride` steps and the last.
    pub frames: Vec<Vec<u8>>,
}

impl Rollout {
    pub fn outcome(&self) -> Outcome {
        classify(self.success, self.approach_step.is_some())
    }
}

/// The phase outcome of an episode: success, else whether the approach was reached.
pub fn classify(success: bool, approach_reached: bool) -> Outcome {
    match (success, approach_reached) {
        (true, _) => Outcome::Success,
        (false, true) => Outcome::ExecutionFailed,
        (false, false) => Outcome::ApproachFailed,
    }
}

/// Where one episode starts.
#[derive(Debug, Clone, Copy)]
pub enum StartSpec<'a> {
    /// An official init state.
    Init(usize),
    /// A sampled layout: the first seed `layout_seed(seed, task, episode, attempt)` whose layout
    /// is farther than [`OFFICIAL_TOLERANCE_M`] from every one of `official`.
    Sampled { seed: u64, task: &'a str, episode: usize, official: &'a [Layout] },
}

/// Resets `env` for `start`; returns the first observation and the layout seed used.
pub fn reset_to(env: &mut dyn Env, start: &StartSpec<'_>, frames: Frames) -> Result<(Observation, Option<u64>)> {
    match *start {
        StartSpec::Init(i) => Ok((env.reset_with(&Reset::Init(i), frames)?, None)),
        StartSpec::Sampled { seed, task, episode, official } => {
            for attempt in 0..MAX_LAYOUT_ATTEMPTS {
                let s = layout_seed(seed, task, episode, attempt);
                let obs = env.reset_with(&Reset::Sampled(s), frames)?;
                let nearest = distance_to_official(&object_xy(env)?, official);
                if nearest >= OFFICIAL_TOLERANCE_M {
                    return Ok((obs, Some(s)));
                }
                tracing::info!(
                    "{task}: sampled layout (seed {s}) is within {nearest:.4} m of an official init state; refused"
                );
            }
            Err(EvalError::Plan(format!(
                "{task} episode {episode}: {MAX_LAYOUT_ATTEMPTS} sampled layouts in a row were look-alikes of official init states"
            )))
        }
    }
}

/// Settings of one episode.
#[derive(Debug, Clone, Copy)]
pub struct RolloutSpec<'a> {
    pub start: StartSpec<'a>,
    pub max_steps: usize,
    /// The object whose vicinity ends the approach phase (`obj_of_interest[0]`).
    pub primary: &'a str,
    pub rule: ApproachRule,
    /// Keep frames for a video, one every `frame_stride` steps (0 = no frames).
    pub frame_stride: usize,
}

/// Runs one episode in `env` with `policy`. Cameras are drawn only for the observations the
/// policy reads (`EpisodePolicy::needs_frames`), or every step when filming.
pub fn run_rollout(env: &mut dyn Env, policy: &mut dyn EpisodePolicy, spec: &RolloutSpec<'_>) -> Result<Rollout> {
    let mut r = Rollout::default();
    let film = spec.frame_stride > 0;
    let frames = |p: &dyn EpisodePolicy| Frames::when(film || p.needs_frames());
    let (mut obs, layout_seed) = reset_to(env, &spec.start, frames(policy))?;
    r.layout_seed = layout_seed;
    let bx = object_box(env.object_extent(spec.primary)?);
    let mut tracker = ApproachTracker::new(spec.rule, bx);
    let start = env.object_pose(spec.primary)?;
    tracker.update(0, obs.ee_pos, start.pos);
    if spec.frame_stride > 0 {
        r.frames.push(obs.agentview.clone());
    }
    for t in 1..=spec.max_steps {
        let t0 = Instant::now();
        let action = policy.act(env, &obs)?;
        let t1 = Instant::now();
        let out = env.step_with(&action, frames(policy))?;
        let pose = env.object_pose(spec.primary)?;
        r.policy_s += (t1 - t0).as_secs_f64();
        r.env_s += t1.elapsed().as_secs_f64();
        tracker.update(t, out.obs.ee_pos, pose.pos);
        tracing::debug!(step = t, action = ?action, ee = ?out.obs.ee_pos, fingers = ?out.obs.gripper_qpos, object = ?pose.pos, "rollout step");
        r.steps = t;
        obs = out.obs;
        let last = out.done || t == spec.max_steps;
        if spec.frame_stride > 0 && (t % spec.frame_stride == 0 || last) {
            r.frames.push(obs.agentview.clone());
        }
        if out.done {
            r.success = true;
            break;
        }
    }
    r.approach_step = tracker.reached_at();
    r.approach_closest_m = Some(tracker.closest()).filter(|d| d.is_finite());
    r.object_moved_step = tracker.moved_at();
    r.grasp_step = policy.grasp_step();
    r.queries = policy.queries();
    Ok(r)
}

/// The simulator's box around an object, as the approach rule takes it.
pub fn object_box(e: sim::Extent) -> ObjectBox {
    ObjectBox { lo: e.lo, hi: e.hi }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn outcomes() {
        assert_eq!(classify(true, true), Outcome::Success);
        assert_eq!(classify(true, false), Outcome::Success);
        assert_eq!(classify(false, true), Outcome::ExecutionFailed);
        assert_eq!(classify(false, false), Outcome::ApproachFailed);
    }
}
