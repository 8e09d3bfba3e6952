//! What `vla eval` can roll out: a [`PolicySource`] makes one [`EpisodePolicy`] per episode
//! (fresh state: an expert's script, a model's nothing), which maps each observation to a 7-D
//! OSC_POSE action. Three sources: the trained VLA (`vla_policy.rs`), the scripted experts (a
//! check of the harness and of the approach rule: they must score ~100% and reach the approach
//! phase before grasping) and the zero-action policy (gripper open; must score ~0% with every
//! failure in the approach phase).
use super::error::{EvalError, Result};
use data::tasks::Task;
use sim::{Env, Observation};

/// The policy of one episode.
pub trait EpisodePolicy: Send {
    /// The action for `obs`, the observation `env` just returned.
    fn act(&mut self, env: &mut dyn Env, obs: &Observation) -> Result<[f32; 7]>;
    /// Forward passes of the policy so far this episode (models that execute action chunks;
    /// `None` for the scripted policies, which have no separate query).
    fn queries(&self) -> Option<usize> {
        None
    }
    /// Step at which the gripper was first commanded to close (scripted experts only).
    fn grasp_step(&self) -> Option<usize> {
        None
    }
    /// Whether the next `act` reads the camera frames of its observation. When it does not, the
    /// environment call before it skips drawing them (`sim::Frames::Skip`: same simulation, same
    /// later pixels). The default is yes.
    fn needs_frames(&self) -> bool {
        true
    }
}

/// Builds episode policies; shared by all worker threads.
pub trait PolicySource: Sync {
    /// `vla`, `expert`, `zero`, ...
    fn kind(&self) -> &str;
    /// The policy for one episode of `task` (`seed` and `episode` seed scripted noise).
    fn episode(&self, task: &Task, seed: u64, episode: usize) -> Result<Box<dyn EpisodePolicy + '_>>;
    /// Whether the policy needs the wrist camera rendered.
    fn needs_wrist(&self) -> bool {
        false
    }
    /// The instruction the policy is prompted with for a task, when it takes one.
    fn prompt(&self, _task_id: &str) -> Option<String> {
        None
    }
}

/// Holds still with the gripper open, like LIBERO's settle action.
pub struct ZeroPolicy;

/// LIBERO's no-op: no motion, gripper open.
pub const ZERO_ACTION: [f32; 7] = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0];

impl EpisodePolicy for ZeroPolicy {
    fn act(&mut self, _env: &mut dyn Env, _obs: &Observation) -> Result<[f32; 7]> {
        Ok(ZERO_ACTION)
    }
    fn needs_frames(&self) -> bool {
        false
    }
}

pub struct ZeroSource;

impl PolicySource for ZeroSource {
    fn kind(&self) -> &str {
        "zero"
    }
    fn episode(&self, _task: &Task, _seed: u64, _episode: usize) -> Result<Box<dyn EpisodePolicy + '_>> {
        Ok(Box::new(ZeroPolicy))
    }
}

/// The scripted expert of a task, seeded per episode.
pub struct ExpertPolicy {
    inner: Box<dyn sim::expert::Expert>,
}

impl EpisodePolicy for ExpertPolicy {
    fn act(&mut self, env: &mut dyn Env, obs: &Observation) -> Result<[f32; 7]> {
        Ok(self.inner.act(env, obs)?)
    }
    fn grasp_step(&self) -> Option<usize> {
        self.inner.grasp_started()
    }
    /// The experts steer by live object poses and proprioception, never by pixels.
    fn needs_frames(&self) -> bool {
        false
    }
}

pub struct ExpertSource;

impl ExpertSource {
    /// Fails early, naming the task, when a task has no scripted expert.
    pub fn check(tasks: &[&Task]) -> Result<Self> {
        for t in tasks {
            sim::expert::expert_for(t.suite.as_str(), t.name, 0).map_err(|e| EvalError::Policy(e.to_string()))?;
        }
        Ok(Self)
    }
}

impl PolicySource for ExpertSource {
    fn kind(&self) -> &str {
        "expert"
    }
    fn episode(&self, task: &Task, seed: u64, episode: usize) -> Result<Box<dyn EpisodePolicy + '_>> {
        let s = super::plan::expert_seed(seed, &task.id(), episode);
        let inner = sim::expert::expert_for(task.suite.as_str(), task.name, s)?;
        Ok(Box::new(ExpertPolicy { inner }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn expert_source_refuses_tasks_without_an_expert_and_zero_is_open() {
        let core = data::task_set::parse_task_set("core").unwrap();
        assert!(ExpertSource::check(&core).is_ok());
        assert_eq!(ZERO_ACTION[6], -1.0);
        assert!(ZERO_ACTION[..6].iter().all(|&v| v == 0.0));
        assert_eq!(ZeroSource.kind(), "zero");
    }
}
