//! `vla eval`: closed-loop evaluation in LIBERO under its protocol (official init states, 10 settle
//! steps, a step limit per episode) with the paper's phase split (§III-D), resumable.
//!
//! `vla eval --checkpoint runs/lt/last --tasks core --episodes 30 --seeds 0,1,2 --workers 2 --out runs/lt/eval`
//!
//! Unset `--tasks/--episodes/--seeds/--max-steps/--workers` come from the checkpoint's `[eval]`
//! section (then the defaults core / 30 / 0,1,2 / 350 / 2), and so do the render mode and size
//! and the chunk execution (`eval/section.rs`: the render follows the training data unless the
//! section or a flag says otherwise), so `--checkpoint DIR --out OUT` alone reproduces the
//! checkpoint's protocol. `--policy expert` and `--policy zero` run the scripted experts and a zero-action
//! policy through the same path (harness checks: ~100% and ~0%).
//! Prints the table, policy ms per step and per query, and environment steps/s; exits non-zero
//! when any planned episode failed to run (the report says how many, and a rerun with
//! `--retry-errors` redoes them).
//!
//! `--shard i/N` runs every N-th episode of the plan into its own `--out`, and `--merge
//! DIR,...` with the same protocol flags combines the N shard directories into the evaluation
//! an unsharded run would have written (`eval/shard.rs`).
//!
//! A checkpoint that predicts K actions per query (`model.chunk`) executes the first
//! `--action-horizon H` of them (default K) before querying again, or, with `--ensemble`, queries
//! every step and executes ACT's temporal ensemble (`eval/chunking.rs`). The two are mutually
//! exclusive, and the choice is part of `eval_config.json`.
use crate::config::{Config, EvalSection};
use crate::eval::chunking::Execution;
use crate::eval::groups;
use crate::eval::plan::{parse_seeds, Plan, StepLimit};
use crate::eval::policy::{ExpertSource, PolicySource, ZeroSource};
use crate::eval::shard::Shard;
use crate::eval::summary::EvalSummary;
use crate::eval::vla_policy::instruction_mode;
use crate::eval::{evaluate, EvalSettings, Evaluated};
use anyhow::{bail, Context, Result};
use data::analysis::groups::Grouping;
use data::task_set::parse_task_set;
use data::tasks::Task;
use std::path::{Path, PathBuf};

pub mod defaults;
pub mod launch;

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum PolicyKind {
    /// The trained policy of --checkpoint.
    Vla,
    /// The scripted experts (harness check: should score ~100%).
    Expert,
    /// Zero actions with the gripper open (harness check: should score 0%).
    Zero,
}

#[derive(clap::Args, Debug, Clone)]
pub struct Args {
    /// Checkpoint directory, run directory (its `last`), or a run's `.../last` or `.../best`
    /// pointer file (`best`: written by `vla select`); needed for --policy vla.
    #[arg(long)]
    pub checkpoint: Option<PathBuf>,
    #[arg(long, value_enum, default_value = "vla")]
    pub policy: PolicyKind,
    /// Tasks: core, core:1,4, core:2-5, pretrain, or suite/name lists.
    #[arg(long)]
    pub tasks: Option<String>,
    /// Episodes per task and seed (each from a different official init state; at most 50).
    #[arg(long)]
    pub episodes: Option<usize>,
    /// Comma-separated seeds, e.g. 0,1,2.
    #[arg(long)]
    pub seeds: Option<String>,
    /// Simulator worker processes (at most 2 on this machine's 2 cores).
    #[arg(long)]
    pub workers: Option<usize>,
    /// Output directory (episodes.jsonl, eval.json, eval.md, success.png, videos/).
    #[arg(long)]
    pub out: PathBuf,
    /// Policy steps per episode: a number (the paper's code: 350) or `libero` (220 / 280 / 300
    /// for libero_spatial / libero_object / libero_goal).
    #[arg(long)]
    pub max_steps: Option<String>,
    #[command(flatten)]
    pub render: super::sim_flags::RenderArgs,
    #[command(flatten)]
    pub sim: super::sim_flags::SimLoopArgs,
    /// Save GIFs of the first N episodes of each task under <out>/videos.
    #[arg(long, default_value_t = 0)]
    pub save_video: usize,
    /// Run again the episodes an earlier run recorded as errors.
    #[arg(long)]
    pub retry_errors: bool,
    /// Inference threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    #[command(flatten)]
    pub execution: defaults::ExecutionArgs,
    /// Run shard i of N: the plan's episodes at positions i-1, i-1+N, ... (1 <= i <= N), into
    /// its own --out; `--merge` combines the N shards into the unsharded evaluation.
    #[arg(long, value_name = "I/N", conflicts_with = "merge")]
    pub shard: Option<String>,
    /// Merge the shard directories (comma-separated, all N of one split, each run with
    /// `--shard i/N` and these same protocol flags) into --out: the episodes.jsonl and eval.json
    /// of the unsharded evaluation. Runs no episode.
    #[arg(long, value_name = "DIR,DIR,...", value_delimiter = ',', num_args = 1.., conflicts_with_all = ["retry_errors", "save_video"])]
    pub merge: Vec<PathBuf>,
}

pub fn run(a: Args) -> Result<()> {
    Resolved::from_args(a)?.execute()
}

/// Everything `vla eval` runs, resolved once from the flags, the checkpoint and its `[eval]`
/// section before the output is claimed or any episode runs: the policy, the task grouping and
/// the settings that `evaluate` (or the shard merge) reads. Nothing after this looks at `Args`.
struct Resolved {
    source: Box<dyn PolicySource>,
    grouping: Grouping,
    settings: EvalSettings,
    merge: Vec<PathBuf>,
}

impl Resolved {
    fn from_args(a: Args) -> Result<Self> {
        let threads = model::configure_threads(a.threads, Some(1));
        let ckpt = checkpoint(&a)?;
        let protocol = Protocol::resolve(&a, ckpt.as_ref())?;
        let (source, execution) = policy_source(&a, ckpt.as_ref(), &protocol, threads)?;
        let grouping = match &ckpt {
            Some(c) => groups::for_checkpoint(&c.dir, &c.run),
            None => Grouping::libero_core_lt(),
        };
        let shard = a.shard.as_deref().map(Shard::parse).transpose()?;
        let settings = settings(&a, ckpt.as_ref(), protocol, source.as_ref(), execution, shard)?;
        Ok(Self { source, grouping, settings, merge: a.merge })
    }

    fn execute(self) -> Result<()> {
        let out = self.settings.run.out.clone();
        let _lock = crate::outputs::claim(&out, crate::outputs::Kind::Evaluation, "--out")?;
        let r = if self.merge.is_empty() {
            evaluate(&self.settings, self.source.as_ref(), &self.grouping)?
        } else {
            crate::eval::shard::merge(&self.settings, &self.merge, self.source.as_ref(), &self.grouping)?
        };
        print_report(&r, &out);
        refuse_incomplete(&r.summary, &out)
    }
}

/// The checkpoint of `--policy vla` and the run config it recorded.
struct Checkpoint {
    dir: PathBuf,
    run: Config,
}

/// The checkpoint `--policy vla` evaluates (`None` for the scripted policies, which warn about
/// the flags they ignore).
fn checkpoint(a: &Args) -> Result<Option<Checkpoint>> {
    if a.policy == PolicyKind::Vla {
        let c = a.checkpoint.as_ref().context(
            "--policy vla needs --checkpoint (a run directory, .../last, .../best or a checkpoint directory)",
        )?;
        let dir = crate::rundir::resolve_checkpoint(c)?;
        let run = crate::trainer::checkpoint::read_policy_files(&dir)?.run_config;
        return Ok(Some(Checkpoint { dir, run }));
    }
    if a.checkpoint.is_some() {
        tracing::warn!("--checkpoint is ignored with --policy {:?}", a.policy);
    }
    if a.execution.any() {
        tracing::warn!("--action-horizon / --ensemble / --sticky-gripper are ignored with --policy {:?}", a.policy);
    }
    Ok(None)
}

/// The evaluation protocol: each flag, else the checkpoint's `[eval]` section, else its default.
struct Protocol {
    section: EvalSection,
    tasks: Vec<&'static Task>,
    plan: Plan,
    workers: usize,
    render: defaults::Render,
}

impl Protocol {
    fn resolve(a: &Args, ckpt: Option<&Checkpoint>) -> Result<Self> {
        let run = ckpt.map(|c| &c.run);
        let section = run.map(|r| r.eval.clone()).unwrap_or_default();
        let tasks = parse_task_set(a.tasks.as_deref().unwrap_or(&section.tasks)).context("--tasks")?;
        let seeds = match &a.seeds {
            Some(s) => parse_seeds(s)?,
            None => section.seeds.clone(),
        };
        let step_limit = match &a.max_steps {
            Some(s) => StepLimit::parse(s)?,
            None => StepLimit::Fixed(section.max_steps),
        };
        let plan = Plan::new(tasks.clone(), seeds, a.episodes.unwrap_or(section.episodes), step_limit)?;
        let workers = a.workers.unwrap_or(section.workers);
        if workers == 0 {
            bail!("--workers must be at least 1");
        }
        let render = a.render.resolve(run);
        Ok(Self { section, tasks, plan, workers, render })
    }
}

/// The policy to evaluate, with the chunk execution of a VLA checkpoint.
fn policy_source(
    a: &Args,
    ckpt: Option<&Checkpoint>,
    p: &Protocol,
    threads: usize,
) -> Result<(Box<dyn PolicySource>, Option<Execution>)> {
    Ok(match a.policy {
        PolicyKind::Vla => {
            let dir = &ckpt.context("checkpoint missing")?.dir;
            let (s, exec) = defaults::load_policy(dir, &p.tasks, &p.section, &a.execution)?;
            tracing::info!(
                "policy {} ({} instructions, {}x{} input, {}, {threads} inference threads)",
                dir.display(),
                instruction_mode(s.run_config()),
                s.config().image_size,
                s.config().image_size,
                exec.describe()
            );
            (Box::new(s), Some(exec))
        }
        PolicyKind::Expert => (Box::new(ExpertSource::check(&p.tasks)?), None),
        PolicyKind::Zero => (Box::new(ZeroSource), None),
    })
}

/// What `evaluate` runs ([`launch::Launch`], shared with `vla select`).
fn settings(
    a: &Args,
    ckpt: Option<&Checkpoint>,
    p: Protocol,
    source: &dyn PolicySource,
    execution: Option<Execution>,
    shard: Option<Shard>,
) -> Result<EvalSettings> {
    launch::Launch {
        source,
        checkpoint: ckpt.map(|c| (c.dir.as_path(), &c.run)),
        plan: p.plan,
        workers: p.workers,
        fast_render: p.render.fast,
        lean_render: p.render.lean,
        render_size: p.render.size,
        sim_loop: a.sim.sim_loop,
        execution,
        starts: None,
        save_video: a.save_video,
        out: a.out.clone(),
        retry_errors: a.retry_errors,
        shard,
    }
    .settings()
}

/// Prints the table, this run's timing and the files written.
fn print_report(r: &Evaluated, out: &Path) {
    println!("{}", r.summary.to_markdown());
    let rep = &r.report;
    if rep.new_episodes > 0 {
        println!(
            "this run: {} new episodes ({} skipped as already recorded), {} policy steps in {:.0} s with {} workers: policy inference {:.2} ms/step{}, environment {:.1} ms/step per worker, {:.1} env steps/s in total ({} worker processes started)",
            rep.new_episodes,
            r.skipped,
            rep.steps,
            rep.wall_s,
            rep.workers,
            1e3 * rep.policy_s / rep.steps.max(1) as f64,
            if rep.queries > 0 {
                format!(" ({:.2} ms per query, {} queries)", 1e3 * rep.policy_s / rep.queries as f64, rep.queries)
            } else {
                String::new()
            },
            1e3 * rep.env_s / rep.steps.max(1) as f64,
            rep.steps as f64 / rep.wall_s.max(1e-9),
            rep.worker_spawns
        );
    } else {
        println!("this run: no new episodes ({} already recorded in {})", r.skipped, out.display());
    }
    println!(
        "wrote {}",
        [Path::new("eval.json"), Path::new("eval.md"), Path::new("success.png")]
            .iter()
            .map(|f| out.join(f).display().to_string())
            .collect::<Vec<_>>()
            .join(", ")
    );
}

/// Fails when a planned episode did not run: the figures leave it out.
fn refuse_incomplete(s: &EvalSummary, out: &Path) -> Result<()> {
    if s.failed + s.missing > 0 {
        bail!(
            "{} of {} planned episodes did not run ({} errors, {} missing); the figures above leave them out. See {}; rerun with --retry-errors to try them again",
            s.failed + s.missing,
            s.planned,
            s.failed,
            s.missing,
            out.join("episodes.jsonl").display()
        );
    }
    Ok(())
}
