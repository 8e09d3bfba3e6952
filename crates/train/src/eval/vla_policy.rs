//! The trained policy in the loop: a checkpoint directory (weights, model config, tokenizer,
//! action statistics, run config) turned into per-step actions with KV-cached greedy decoding.
//!
//! The inference itself (preprocessing exactly as in training, decoding, de-tokenisation) is the
//! sim-free `policy` crate's [`policy::Policy`], shared with `vla serve` and the Python package;
//! this file adds what evaluation needs around it:
//! - the observation is the bridge's (upright frames at the render size, proprio
//!   `[ee_pos(3), ee_axis_angle(3), gripper_qpos(2)]` as the datasets store `ee_states` +
//!   `gripper_states`);
//! - the instruction is LIBERO's `task.instruction`, or its APA Step 3 form
//!   `format_original(...)` when the run trained with `data.format_instructions` (paper §IV).
//!
//! Which actions of a chunk run, and when the policy is queried again, is `chunking.rs`'s
//! [`Executor`], one per episode.
use super::chunking::{Action, Execution, Executor};
use super::error::{EvalError, Result};
use super::policy::{EpisodePolicy, PolicySource};
use crate::config::Config;
use crate::trainer::checkpoint::read_policy_files;
use data::tasks::Task;
pub use policy::{prepare_frame, Prompt};
use policy::{Frames, Policy};
use sim::{Env, Observation};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

pub struct VlaSource {
    core: Policy,
    prompts: HashMap<String, Prompt>,
    run_config: Config,
    dir: PathBuf,
    execution: Execution,
}

/// `original` or `apa`: which instruction wording the run trained with.
pub fn instruction_mode(run: &Config) -> &'static str {
    if run.data.format_instructions {
        "apa"
    } else {
        "original"
    }
}

/// The evaluation prompt of a task under a run's config.
pub fn prompt_text(run: &Config, task: &Task) -> Result<String> {
    if run.data.format_instructions {
        data::instruction::format_original(task.instruction)
            .map_err(|e| EvalError::Policy(format!("{}: {e}", task.id())))
    } else {
        Ok(task.instruction.to_string())
    }
}

/// The proprio vector of an observation, in the datasets' order.
pub fn proprio_of(obs: &Observation) -> [f32; model::PROPRIO_DIM] {
    let (p, o, g) = (obs.ee_pos, obs.ee_axis_angle, obs.gripper_qpos);
    [p[0], p[1], p[2], o[0], o[1], o[2], g[0], g[1]].map(|v| v as f32)
}

impl VlaSource {
    /// Loads a checkpoint directory and encodes the prompts of `tasks`. Chunks are executed
    /// whole (H = K) until [`VlaSource::with_execution`] says otherwise.
    pub fn load(dir: &Path, tasks: &[&Task]) -> Result<Self> {
        let files = read_policy_files(dir).map_err(|e| EvalError::Policy(format!("{e:#}")))?;
        policy::weights::verify_weights(dir).map_err(|e| EvalError::Policy(format!("{e:#}")))?;
        let weights = dir.join("model.safetensors");
        let core = Policy::new(files.model_config, &weights, files.action_stats, files.proprio_stats, files.tokenizer)?;
        let mut prompts = HashMap::new();
        for t in tasks {
            let text = prompt_text(&files.run_config, t)?;
            prompts.insert(t.id(), core.encode_prompt(&t.id(), &text)?);
        }
        let execution = Execution::resolve(core.config().chunk, None, false, None)?;
        Ok(Self { core, execution, prompts, run_config: files.run_config, dir: dir.to_path_buf() })
    }

    /// Sets how chunks are executed (validated against this checkpoint's K by the caller, see
    /// [`Execution::resolve`]).
    pub fn with_execution(mut self, execution: Execution) -> Result<Self> {
        if execution.chunk != self.core.config().chunk {
            return Err(EvalError::Policy(format!(
                "execution planned for chunk {}, the checkpoint predicts {}",
                execution.chunk,
                self.core.config().chunk
            )));
        }
        self.execution = execution;
        Ok(self)
    }

    /// The proprio token's input for `obs`: [`proprio_of`], standardised as in training when the
    /// checkpoint has statistics (`trainer::to_batch` applies the same `ProprioStats`).
    pub fn proprio_input(&self, obs: &Observation) -> [f32; model::PROPRIO_DIM] {
        self.core.proprio_input(proprio_of(obs))
    }

    pub fn execution(&self) -> Execution {
        self.execution
    }

    pub fn config(&self) -> &model::VlaConfig {
        self.core.config()
    }

    pub fn run_config(&self) -> &Config {
        &self.run_config
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    pub fn prompt(&self, task_id: &str) -> Option<&Prompt> {
        self.prompts.get(task_id)
    }

    /// The first action of the chunk for one observation (one forward pass).
    pub fn act(&self, prompt: &Prompt, obs: &Observation) -> Result<Action> {
        self.predict_chunk(prompt, obs)?
            .into_iter()
            .next()
            .ok_or_else(|| EvalError::Policy("the model returned an empty chunk".into()))
    }

    /// The K actions predicted from one observation (batch 1, one forward pass), in time order.
    pub fn predict_chunk(&self, prompt: &Prompt, obs: &Observation) -> Result<Vec<Action>> {
        Ok(self.chunk_of(prompt, obs)?)
    }

    fn chunk_of(&self, prompt: &Prompt, obs: &Observation) -> policy::Result<Vec<Action>> {
        let frames = Frames {
            image_size: obs.image_size,
            agentview: &obs.agentview,
            wrist: obs.wrist.as_deref(),
            proprio: proprio_of(obs),
        };
        self.core.predict_chunk(prompt, &frames, self.execution.median_decoding)
    }
}

/// One episode: the shared model plus this episode's own chunk queue / ensemble buffer.
struct VlaEpisode<'a> {
    src: &'a VlaSource,
    prompt: &'a Prompt,
    exec: Executor,
}

impl EpisodePolicy for VlaEpisode<'_> {
    fn act(&mut self, _env: &mut dyn Env, obs: &Observation) -> Result<[f32; 7]> {
        let (src, prompt) = (self.src, self.prompt);
        Ok(self.exec.next(|| src.chunk_of(prompt, obs))?)
    }
    fn queries(&self) -> Option<usize> {
        Some(self.exec.queries())
    }
    /// Only the steps that query the model read pixels (with a chunk executed open loop, one in H).
    fn needs_frames(&self) -> bool {
        self.exec.will_query()
    }
}

impl PolicySource for VlaSource {
    fn kind(&self) -> &str {
        "vla"
    }
    fn episode(&self, task: &Task, _seed: u64, _episode: usize) -> Result<Box<dyn EpisodePolicy + '_>> {
        let prompt = self
            .prompts
            .get(&task.id())
            .ok_or_else(|| EvalError::Policy(format!("no prompt prepared for {}", task.id())))?;
        Ok(Box::new(VlaEpisode { src: self, prompt, exec: Executor::new(self.execution) }))
    }
    fn needs_wrist(&self) -> bool {
        self.core.config().use_wrist
    }
    fn prompt(&self, task_id: &str) -> Option<String> {
        self.prompts.get(task_id).map(|p| p.text.clone())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use data::format::Image;
    use model::{ActionTokenizer, Vla, VlaConfig};

    #[test]
    fn frames_are_resized_like_the_loader_and_proprio_is_in_dataset_order() {
        let frame: Vec<u8> = (0..128 * 128 * 3).map(|i| (i % 251) as u8).collect();
        let img = Image::new(128, 128, frame.clone()).unwrap();
        assert_eq!(prepare_frame(&frame, 128, 64).unwrap(), data::loader::resize(&img, 64));
        assert_eq!(prepare_frame(&frame, 128, 128).unwrap(), frame);
        assert!(prepare_frame(&frame[..10], 128, 64).is_err());
        let obs = Observation {
            ee_pos: [1.0, 2.0, 3.0],
            ee_axis_angle: [4.0, 5.0, 6.0],
            gripper_qpos: [7.0, 8.0],
            ..Default::default()
        };
        assert_eq!(proprio_of(&obs), [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0]);
        // A checkpoint without proprio_stats.json is fed raw proprio; one with it, standardised.
        let mut s = tiny_source(1);
        assert_eq!(s.proprio_input(&obs), proprio_of(&obs));
        s.core.set_proprio_stats(Some(model::ProprioStats { mean: [1.0; 8], std: [0.5; 8] }));
        assert_eq!(s.proprio_input(&obs), [0.0, 2.0, 4.0, 6.0, 8.0, 10.0, 12.0, 14.0]);
    }

    /// The VLA source over a freshly initialised tiny model predicting `chunk` actions, with the
    /// wrist camera and proprio on.
    fn tiny_source(chunk: usize) -> VlaSource {
        let mut cfg = VlaConfig::tiny();
        cfg.chunk = chunk;
        cfg.parallel_decoding = chunk > 1;
        cfg.use_wrist = true;
        cfg.use_proprio = true;
        let varmap = candle_nn::VarMap::new();
        let model = Vla::new(&cfg, model::seeded_var_builder(&varmap, 3)).unwrap();
        let stats = model::ActionStats { q01: [-0.5; 7], q99: [0.5; 7] };
        let task = &data::tasks::CORE_TASKS[0].task;
        let prompt = Prompt { text: task.instruction.into(), ids: vec![5, 6, 7, 0], len: 3 };
        let tokenizer = model::TextTokenizer::train(&[task.instruction.to_string()]).unwrap();
        let core = Policy::from_model(model, varmap, cfg, ActionTokenizer::new(stats).unwrap(), None, tokenizer);
        VlaSource {
            core,
            execution: Execution::resolve(chunk, None, false, None).unwrap(),
            prompts: HashMap::from([(task.id(), prompt)]),
            run_config: Config::default(),
            dir: PathBuf::new(),
        }
    }

    fn obs(size: usize, i: usize) -> Observation {
        let frame: Vec<u8> = (0..size * size * 3).map(|j| ((i * 31 + j * 7) % 256) as u8).collect();
        Observation {
            image_size: size,
            wrist: Some(frame.iter().map(|v| 255 - v).collect()),
            agentview: frame,
            ee_pos: [0.1 * i as f64, 0.0, 1.0],
            gripper_qpos: [0.04, -0.04],
            ..Default::default()
        }
    }

    /// The VLA episode ignores the environment; every call fails loudly.
    struct NoEnv(sim::TaskInfo);
    impl Env for NoEnv {
        fn info(&self) -> &sim::TaskInfo {
            &self.0
        }
        fn reset_with(&mut self, _: &sim::Reset, _: sim::Frames) -> sim::Result<Observation> {
            Err(sim::SimError::Invalid("no env".into()))
        }
        fn step_with(&mut self, _: &[f32], _: sim::Frames) -> sim::Result<sim::StepOutput> {
            Err(sim::SimError::Invalid("no env".into()))
        }
        fn check_success(&mut self) -> sim::Result<bool> {
            Err(sim::SimError::Invalid("no env".into()))
        }
        fn object_pose(&mut self, _: &str) -> sim::Result<sim::Pose> {
            Err(sim::SimError::Invalid("no env".into()))
        }
        fn region_half_size(&mut self, _: &str) -> sim::Result<[f64; 3]> {
            Err(sim::SimError::Invalid("no env".into()))
        }
        fn object_extent(&mut self, _: &str) -> sim::Result<sim::Extent> {
            Err(sim::SimError::Invalid("no env".into()))
        }
        fn get_state(&mut self) -> sim::Result<Vec<f64>> {
            Err(sim::SimError::Invalid("no env".into()))
        }
        fn set_state_with(&mut self, _: &[f64], _: sim::Frames) -> sim::Result<Observation> {
            Err(sim::SimError::Invalid("no env".into()))
        }
        fn init_states(&mut self) -> sim::Result<Vec<Vec<f64>>> {
            Err(sim::SimError::Invalid("no env".into()))
        }
        fn model_xml(&mut self) -> sim::Result<String> {
            Err(sim::SimError::Invalid("no env".into()))
        }
        fn scene_layout(&mut self) -> sim::Result<sim::SceneLayout> {
            Err(sim::SimError::Invalid("no env".into()))
        }
        fn body_poses(&mut self, _: &[String]) -> sim::Result<Vec<sim::Pose>> {
            Err(sim::SimError::Invalid("no env".into()))
        }
        fn set_body_poses(&mut self, _: &[(String, sim::Pose)]) -> sim::Result<()> {
            Err(sim::SimError::Invalid("no env".into()))
        }
    }

    #[test]
    fn a_chunk_model_is_queried_once_per_horizon_and_every_episode_starts_fresh() {
        let task = &data::tasks::CORE_TASKS[0].task;
        let src = tiny_source(3);
        let p = src.prompt(&task.id()).unwrap().clone();
        let chunk = src.predict_chunk(&p, &obs(64, 0)).unwrap();
        assert_eq!(chunk.len(), 3);
        assert!(chunk.iter().all(|a| a[6].abs() == 1.0 && a[..6].iter().all(|v| v.abs() <= 0.5)), "{chunk:?}");
        assert_eq!(src.act(&p, &obs(64, 0)).unwrap(), chunk[0]);
        let mut env = NoEnv(Default::default());
        for (exec, queries) in [
            (Execution::resolve(3, None, false, None).unwrap(), 2),
            (Execution::resolve(3, Some(2), false, None).unwrap(), 3),
            (Execution::resolve(3, None, true, None).unwrap(), 5),
        ] {
            let src = tiny_source(3).with_execution(exec).unwrap();
            let mut firsts = Vec::new();
            for episode in 0..2 {
                let mut pol = src.episode(task, 0, episode).unwrap();
                assert_eq!(pol.queries(), Some(0), "{exec:?}: episode {episode} starts with an empty queue");
                let acts: Vec<[f32; 7]> = (0..5).map(|i| pol.act(&mut env, &obs(64, i)).unwrap()).collect();
                assert_eq!(pol.queries(), Some(queries), "{exec:?}");
                firsts.push(acts[0]);
            }
            assert_eq!(firsts[0], firsts[1], "{exec:?}: the second episode does not reuse the first one's chunk");
            assert_eq!(firsts[0], chunk[0], "{exec:?}: step 0 executes the first action of the first chunk");
        }
        assert!(tiny_source(3).with_execution(Execution::single_step()).is_err(), "K mismatch refused");
        let mut no_wrist = obs(64, 0);
        no_wrist.wrist = None;
        assert!(src.predict_chunk(&p, &no_wrist).is_err(), "a wrist model without a wrist frame");
    }

    #[test]
    fn prompts_follow_the_run_config() {
        let t = &data::tasks::CORE_TASKS[3].task;
        let mut c = Config::default();
        assert_eq!(prompt_text(&c, t).unwrap(), t.instruction);
        assert_eq!(instruction_mode(&c), "original");
        c.data.format_instructions = true;
        let p = prompt_text(&c, t).unwrap();
        assert!(p.starts_with("approach the ketchup then"), "{p}");
        assert_eq!(instruction_mode(&c), "apa");
    }
}
