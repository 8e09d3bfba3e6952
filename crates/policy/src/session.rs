//! A loaded policy as its users outside `vla eval` drive it: an instruction and one LIBERO
//! observation in, the checkpoint's chunk out ([`Session::predict`]), or one action per call
//! with the chunks executed as the checkpoint's evaluation executes them ([`Session::act`]).
//! `predict` takes `&self`, so one session serves many callers (threads, server clients);
//! `act` owns one episode's executor, started afresh by [`Session::reset`].
use crate::chunking::{Action, Execution, Executor};
use crate::error::{PolicyError, Result};
use crate::files::{self, Loaded};
use crate::inference::Prompt;
use crate::observation::LiberoObservation;
use std::collections::HashMap;
use std::path::Path;
use std::sync::Mutex;

pub struct Session {
    loaded: Loaded,
    execution: Execution,
    executor: Executor,
    /// Encoded prompts by instruction (the tokenizer's warnings then come once per wording).
    prompts: Mutex<HashMap<String, Prompt>>,
}

impl Session {
    /// Loads a policy directory ([`files::load`]) with the chunk execution its run config records.
    pub fn load(path: &Path) -> Result<Self> {
        let loaded = files::load(path)?;
        let execution = loaded.preprocessing.execution(loaded.policy.config().chunk)?;
        Ok(Self { loaded, execution, executor: Executor::new(execution), prompts: Mutex::new(HashMap::new()) })
    }

    pub fn loaded(&self) -> &Loaded {
        &self.loaded
    }

    pub fn execution(&self) -> Execution {
        self.execution
    }

    /// The encoded prompt of `instruction` under the run's wording.
    pub fn prompt(&self, instruction: &str) -> Result<Prompt> {
        let mut cache = self.prompts.lock().map_err(|_| PolicyError::Policy("prompt cache poisoned".into()))?;
        if let Some(p) = cache.get(instruction) {
            return Ok(p.clone());
        }
        if instruction.trim().is_empty() {
            return Err(PolicyError::Input("the instruction is empty".into()));
        }
        let text = self.loaded.preprocessing.prompt_text(instruction)?;
        let p = self.loaded.policy.encode_prompt("instruction", &text)?;
        cache.insert(instruction.to_string(), p.clone());
        Ok(p)
    }

    /// The K actions the policy predicts for one observation.
    pub fn predict(&self, obs: &LiberoObservation, instruction: &str) -> Result<Vec<Action>> {
        let prompt = self.prompt(instruction)?;
        self.loaded.policy.predict_chunk(&prompt, &obs.frames(), self.execution.median_decoding)
    }

    /// The next action of the episode: a new chunk when the executor's queue is empty (or every
    /// step with ensembling), else the next queued action.
    pub fn act(&mut self, obs: &LiberoObservation, instruction: &str) -> Result<Action> {
        let prompt = self.prompt(instruction)?;
        let (policy, median) = (&self.loaded.policy, self.execution.median_decoding);
        self.executor.next(|| policy.predict_chunk(&prompt, &obs.frames(), median))
    }

    /// Whether the next [`Session::act`] queries the model (reads the observation's pixels).
    pub fn will_query(&self) -> bool {
        self.executor.will_query()
    }

    /// Starts a new episode: the queued actions and the ensemble buffer are dropped.
    pub fn reset(&mut self) {
        self.executor = Executor::new(self.execution);
    }

    /// Forward passes since the last reset.
    pub fn queries(&self) -> usize {
        self.executor.queries()
    }

    /// What a client needs to know about the policy (`vla serve` sends it on connect).
    pub fn metadata(&self) -> serde_json::Value {
        let cfg = self.loaded.policy.config();
        let pre = &self.loaded.preprocessing;
        serde_json::json!({
            "policy": self.loaded.dir.display().to_string(),
            "action_dim": model::ACTION_DIM,
            "chunk": cfg.chunk,
            "action_horizon": self.execution.action_horizon,
            "execution": self.execution.describe(),
            "model_image_size": cfg.image_size,
            "render_size": pre.render_size(),
            "fast_render": pre.eval.fast_render || pre.eval.lean_render,
            "lean_render": pre.eval.lean_render,
            "use_wrist": cfg.use_wrist,
            "use_proprio": cfg.use_proprio,
            "instructions": if pre.format_instructions { "apa" } else { "original" },
        })
    }
}
