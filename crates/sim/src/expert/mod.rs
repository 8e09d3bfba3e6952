//! Scripted experts for LIBERO tasks: waypoint state machines over live object poses that emit
//! LIBERO's 7-D OSC_POSE delta actions (gripper −1 open, +1 close). They produce the
//! demonstrations the long-tail datasets are built from (paper §4, "Datasets": LIBERO-Core tasks
//! with per-task demo counts), since no LIBERO demonstration files are available offline.
//!
//! - [`controller`]: pose-servo helpers (delta action from a target pose, clipped to [-1, 1]).
//! - [`waypoint`]: the shared state machine ([`waypoint::Scripted`]) and the [`waypoint::Skill`] trait.
//! - [`pick_place`], [`push`], [`rack`], [`articulated`] (drawers, the stove knob): the skills. [`registry`]: task → skill and parameters.
//! - [`noise`]: seeded variation, so every seed gives a different demonstration.
//! - [`dart`]: DART noise injection (executed action = label + noise) for `vla datagen --dart`.
//!
//! [`expert_for`] builds the expert of a task; [`run_episode`] runs it from a reset and judges the
//! final state.
pub mod articulated;
pub mod controller;
pub mod dart;
pub mod noise;
pub mod pick_place;
pub mod push;
pub mod rack;
pub mod registry;
pub mod waypoint;

use crate::env::Env;
use crate::error::{Result, SimError};
use crate::obs::{Observation, Reset};
pub use registry::TaskSet;

/// A scripted policy for one task and one seed.
pub trait Expert: Send {
    /// The next action for observation `obs` (the one `env` just returned). Objects' live poses
    /// are read from `env`. Once [`Expert::finished`] is true this returns a hold action.
    fn act(&mut self, env: &mut dyn Env, obs: &Observation) -> Result<[f32; 7]>;
    /// The script has run to its end.
    fn finished(&self) -> bool;
    /// The current phase's name ("approach", "descend", "close", ..., "done").
    fn phase(&self) -> &str;
    /// Step index at which the gripper was first commanded to close.
    fn grasp_started(&self) -> Option<usize>;
    /// Phases entered so far, with the step each began at.
    fn phase_log(&self) -> &[(&'static str, usize)] {
        &[]
    }
}

/// The expert for a LIBERO task, with seeded noise (every seed adds some).
pub fn expert_for(suite: &str, task: &str, seed: u64) -> Result<Box<dyn Expert>> {
    let entry = registry::find(suite, task).ok_or_else(|| {
        let list: Vec<String> = supported_tasks().iter().map(|(s, t)| format!("  {s}/{t}")).collect();
        SimError::Invalid(format!("no scripted expert for {suite}/{task}; supported tasks:\n{}", list.join("\n")))
    })?;
    let mut jitter = noise::Jitter::new(seed);
    let skill = skill_for((entry.recipe)(), &mut jitter);
    Ok(Box::new(waypoint::Scripted::new(skill, jitter)))
}

/// The running skill of a recipe, its noise drawn from `jitter`.
fn skill_for(recipe: registry::Recipe, jitter: &mut noise::Jitter) -> Box<dyn waypoint::Skill> {
    use registry::Recipe;
    match recipe {
        Recipe::PickPlace(p) => Box::new(pick_place::PickPlaceSkill::new(p, jitter)),
        Recipe::Push(p) => Box::new(push::PushSkill::new(p, jitter)),
        Recipe::Drawer(d) => Box::new(articulated::DrawerPullSkill::new(d, jitter)),
        Recipe::Knob(k) => Box::new(articulated::KnobTurnSkill::new(k, jitter)),
        Recipe::Chain(steps) => {
            Box::new(articulated::Chain::new(steps.into_iter().map(|r| skill_for(r, jitter)).collect()))
        }
    }
}

/// Every task with an expert, as (suite, task), core tasks first.
pub fn supported_tasks() -> Vec<(&'static str, &'static str)> {
    registry::ENTRIES.iter().map(|e| (e.suite, e.task)).collect()
}

/// The supported tasks of one group.
pub fn tasks_in(set: TaskSet) -> Vec<(&'static str, &'static str)> {
    registry::ENTRIES.iter().filter(|e| e.set == set).map(|e| (e.suite, e.task)).collect()
}

/// No-op steps after the expert finishes and before success is judged, so that a momentary
/// success (an object still sliding or toppling) does not count.
pub const SETTLE_STEPS: usize = 15;

/// One expert rollout.
#[derive(Debug, Clone, Default)]
pub struct Episode {
    /// The expert's actions, one per control step (the settle steps are not included).
    pub actions: Vec<[f32; 7]>,
    /// With `record`: the observation each action was chosen from (same length as `actions`).
    pub observations: Vec<Observation>,
    /// With `record`: the flattened MuJoCo state at each of those observations.
    pub states: Vec<Vec<f64>>,
    /// `check_success` after the expert finished and [`SETTLE_STEPS`] more no-op steps.
    pub success: bool,
    /// Control steps the expert took.
    pub steps: usize,
    /// The expert ran to its end within the step limit.
    pub finished: bool,
    /// The flattened MuJoCo state after the reset (and its settle steps).
    pub init_state: Vec<f64>,
    /// Step at which the gripper first closed.
    pub grasp_step: Option<usize>,
    /// Phases with their start steps.
    pub phases: Vec<(&'static str, usize)>,
}

/// Resets `env`, runs `expert` until it finishes or `max_steps` pass, holds still for
/// [`SETTLE_STEPS`] and judges success on that final state.
/// Cameras are drawn only with `record` (the experts never read pixels).
pub fn run_episode(
    env: &mut dyn Env,
    expert: &mut dyn Expert,
    reset: &Reset,
    max_steps: usize,
    record: bool,
) -> Result<Episode> {
    let frames = crate::Frames::when(record);
    let mut obs = env.reset_with(reset, frames)?;
    let init_state = env.get_state()?;
    let mut ep = Episode { init_state, ..Default::default() };
    let mut last_gripper = -1.0f32;
    while ep.actions.len() < max_steps {
        let a = expert.act(env, &obs)?;
        if expert.finished() {
            break;
        }
        if record {
            ep.states.push(if ep.states.is_empty() { ep.init_state.clone() } else { env.get_state()? });
            ep.observations.push(obs);
        }
        last_gripper = a[6];
        ep.actions.push(a);
        obs = env.step_with(&a, frames)?.obs;
    }
    ep.steps = ep.actions.len();
    ep.finished = expert.finished();
    let hold = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, last_gripper];
    for _ in 0..SETTLE_STEPS {
        env.step_with(&hold, crate::Frames::Skip)?;
    }
    ep.success = env.check_success()?;
    ep.grasp_step = expert.grasp_started();
    ep.phases = expert.phase_log().to_vec();
    Ok(ep)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unsupported_task_names_the_supported_ones() {
        let task = "LIVING_ROOM_SCENE2_put_both_the_alphabet_soup_and_the_tomato_sauce_in_the_basket";
        let err = expert_for("libero_10", task, 0).err().map(|e| e.to_string()).unwrap_or_default();
        assert!(err.contains(&format!("no scripted expert for libero_10/{task}")), "{err}");
        for (s, t) in supported_tasks() {
            assert!(err.contains(&format!("{s}/{t}")), "error does not list {s}/{t}");
        }
    }

    #[test]
    fn task_groups_partition_the_supported_tasks() {
        let (core, pre) = (tasks_in(TaskSet::Core), tasks_in(TaskSet::Pretrain));
        assert_eq!(core.len(), 10);
        assert_eq!(core.len() + pre.len(), supported_tasks().len());
        assert!(core.iter().all(|t| !pre.contains(t)));
        for (s, t) in supported_tasks() {
            assert!(expert_for(s, t, 3).is_ok(), "{s}/{t}");
        }
    }
}
