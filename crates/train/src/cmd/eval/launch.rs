//! The [`EvalSettings`] of one evaluation, built one way for `vla eval` and `vla select`: the
//! worker scenes (render size and mode, the wrist camera when the policy reads it), the approach
//! rule, and the manifest (`eval_config.json`) a resumed run must match. The two programs differ
//! only in what they resolve before (flags, the checkpoint's run config) and pass in here.
use crate::config::Config;
use crate::eval::chunking::Execution;
use crate::eval::plan::Plan;
use crate::eval::policy::PolicySource;
use crate::eval::record::Manifest;
use crate::eval::runner::RunOptions;
use crate::eval::shard::Shard;
use crate::eval::vla_policy::instruction_mode;
use crate::eval::EvalSettings;
use anyhow::{Context, Result};
use data::analysis::phases::ApproachRule;
use sim::EnvOptions;
use std::path::{Path, PathBuf};

/// What one evaluation runs, as resolved by its program.
pub struct Launch<'a> {
    pub source: &'a dyn PolicySource,
    /// The evaluated checkpoint's directory and the run config it recorded (`--policy vla`).
    pub checkpoint: Option<(&'a Path, &'a Config)>,
    pub plan: Plan,
    pub workers: usize,
    pub fast_render: bool,
    pub lean_render: bool,
    pub render_size: usize,
    pub sim_loop: sim::SimLoop,
    pub execution: Option<Execution>,
    /// How episodes start when not from official init states (`vla select`: sampled layouts).
    pub starts: Option<String>,
    pub save_video: usize,
    pub out: PathBuf,
    pub retry_errors: bool,
    /// `vla eval --shard i/N`: the plan's share this process runs (`eval/shard.rs`).
    pub shard: Option<Shard>,
}

impl Launch<'_> {
    pub fn settings(self) -> Result<EvalSettings> {
        let env = EnvOptions {
            image_size: self.render_size,
            wrist: self.source.needs_wrist(),
            fast_render: self.fast_render,
            lean_render: self.lean_render,
            sim_loop: self.sim_loop,
            ..Default::default()
        };
        let rule = ApproachRule::default();
        let weights_sha256 = match self.checkpoint {
            Some((dir, _)) => Some(policy::weights::sha256_file(&dir.join(policy::weights::WEIGHTS))?),
            None => None,
        };
        let manifest = Manifest {
            policy: self.source.kind().to_string(),
            checkpoint: self
                .checkpoint
                .map(|(dir, _)| std::fs::canonicalize(dir).unwrap_or_else(|_| dir.to_path_buf()).display().to_string()),
            instructions: self.checkpoint.map(|(_, run)| instruction_mode(run).to_string()),
            step_limit: self.plan.step_limit.to_string(),
            render_size: self.render_size,
            fast_render: self.fast_render,
            lean_render: self.lean_render,
            sim_loop: Some(self.sim_loop.name().to_string()),
            settle_steps: env.settle_steps,
            approach_rule: rule,
            action_execution: self.execution,
            starts: self.starts,
            weights_sha256,
            shard: self.shard.map(|s| s.to_string()),
        };
        let plan = match self.shard {
            Some(s) => s.select(self.plan),
            None => self.plan,
        };
        Ok(EvalSettings {
            plan,
            run: RunOptions {
                worker_exe: std::env::current_exe().context("locating the vla executable")?,
                workers: self.workers,
                env,
                rule,
                save_video: self.save_video,
                out: self.out,
            },
            manifest,
            retry_errors: self.retry_errors,
        })
    }
}
