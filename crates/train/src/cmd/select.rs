//! `vla select`: checkpoint selection by rollouts (robomimic §5, LIBERO's best of
//! periodic evaluations). Evaluates a run's `ckpt-<step>/` checkpoints closed loop on a few
//! episodes per task that start from freshly sampled layouts — never from the 50 official init
//! states, which stay held out for the reported `vla eval` — and writes the best one's name to
//! the run's `best` pointer (same format as `last`; `vla eval --checkpoint RUN/best`).
//!
//! `vla select --run runs/full [--last 3] [--episodes 5] [--tasks core:1,4] [--workers 2]`
//!
//! Every checkpoint sees the same layouts (`eval::plan::layout_seed`), a paired comparison.
//! Each checkpoint's episodes go to `RUN/selection/ckpt-<step>/` through the evaluation driver
//! (`episodes.jsonl`, appended as they finish; a rerun skips recorded episodes and refuses other
//! settings); `RUN/selection.json` and `RUN/selection.md` (printed) hold the table. The best has
//! the highest mean success over tasks, ties to the later checkpoint (`eval/selection.rs`).
//! Render mode and size and chunk execution follow each checkpoint like `vla eval`'s do.
use crate::cmd::eval::defaults;
use crate::cmd::eval::launch::Launch;
use crate::eval::evaluate;
use crate::eval::groups;
use crate::eval::plan::{Plan, StepLimit};
use crate::eval::record::EpisodeLog;
use crate::eval::selection::{pick_best, CheckpointResult, Selection, SELECTION_VERSION, TIE_RULE};
use crate::rundir::{ckpt_name, write_atomic, write_json, write_pointer};
use anyhow::{bail, Context, Result};
use data::task_set::parse_task_set;
use data::tasks::Task;
use std::path::{Path, PathBuf};

#[derive(clap::Args, Debug, Clone)]
pub struct Args {
    /// Run directory (`train.out`) holding `ckpt-<step>/` checkpoints.
    #[arg(long)]
    pub run: PathBuf,
    /// Only the N newest checkpoints (default: every one present).
    #[arg(long)]
    pub last: Option<usize>,
    /// Sampled-layout episodes per task and checkpoint.
    #[arg(long, default_value_t = 5)]
    pub episodes: usize,
    /// Tasks (default: the run's training tasks, `data.tasks`, else its `[eval] tasks`).
    #[arg(long)]
    pub tasks: Option<String>,
    /// Seed of the layout seeds (the same layouts for every checkpoint).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Simulator worker processes (default: the checkpoint's `[eval] workers`, 2).
    #[arg(long)]
    pub workers: Option<usize>,
    /// Policy steps per episode: a number or `libero` (default: the checkpoint's `[eval] max_steps`).
    #[arg(long)]
    pub max_steps: Option<String>,
    /// Render mode and size, as `vla eval` (default: each checkpoint's `[eval]` / training data).
    #[command(flatten)]
    pub render: super::sim_flags::RenderArgs,
    #[command(flatten)]
    pub sim: super::sim_flags::SimLoopArgs,
    /// Chunk execution, as `vla eval` (default: the checkpoint's `[eval]` keys).
    #[command(flatten)]
    pub execution: defaults::ExecutionArgs,
    /// Run again the episodes an earlier run recorded as errors.
    #[arg(long)]
    pub retry_errors: bool,
    /// Inference threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
}

/// `ckpt-<step>/` directories with weights, by step; the newest `last` of them when given.
pub fn list_checkpoints(run: &Path, last: Option<usize>) -> Result<Vec<(usize, PathBuf)>> {
    let mut out: Vec<(usize, PathBuf)> = std::fs::read_dir(run)
        .with_context(|| format!("reading run directory {}", run.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.join("model.safetensors").is_file())
        .filter_map(|p| {
            let step = p.file_name()?.to_str()?.strip_prefix("ckpt-")?.parse::<usize>().ok()?;
            Some((step, p))
        })
        .collect();
    out.sort();
    if let Some(n) = last {
        out.drain(..out.len().saturating_sub(n));
    }
    Ok(out)
}

pub fn run(a: Args) -> Result<()> {
    let threads = model::configure_threads(a.threads, Some(1));
    let p = Protocol::resolve(&a)?;
    tracing::info!(
        "selecting among {} checkpoints of {} on {} tasks x {} sampled-layout episodes",
        p.ckpts.len(),
        a.run.display(),
        p.tasks.len(),
        a.episodes
    );
    let _lock = crate::outputs::claim(&a.run.join("selection"), crate::outputs::Kind::Selection, "--run")?;
    let mut rows = Vec::new();
    for (step, dir) in &p.ckpts {
        rows.push(evaluate_checkpoint(&a, &p, *step, dir, threads)?);
    }
    let sel = write_selection(&a, &p, rows)?;
    write_best(&a.run, &sel)
}

/// The checkpoints to compare and what every one of them is evaluated on: each flag, else the
/// newest checkpoint's run config.
struct Protocol {
    ckpts: Vec<(usize, PathBuf)>,
    tasks: Vec<&'static Task>,
    plan: Plan,
    workers: usize,
}

impl Protocol {
    fn resolve(a: &Args) -> Result<Self> {
        if a.last == Some(0) {
            bail!("--last must be at least 1");
        }
        let ckpts = list_checkpoints(&a.run, a.last)?;
        let Some((_, newest)) = ckpts.last() else {
            bail!("{} holds no checkpoint directories (ckpt-<step>/ with model.safetensors)", a.run.display());
        };
        let newest_run = crate::trainer::checkpoint::read_policy_files(newest)?.run_config;
        let tasks = match &a.tasks {
            Some(t) => parse_task_set(t).context("--tasks")?,
            None => parse_task_set(&newest_run.data.tasks)
                .or_else(|_| parse_task_set(&newest_run.eval.tasks))
                .context("the run's data.tasks / eval.tasks (give --tasks)")?,
        };
        let step_limit = match &a.max_steps {
            Some(s) => StepLimit::parse(s)?,
            None => StepLimit::Fixed(newest_run.eval.max_steps),
        };
        let plan = Plan::sampled(tasks.clone(), vec![a.seed], a.episodes, step_limit)?;
        let workers = a.workers.unwrap_or(newest_run.eval.workers);
        if workers == 0 {
            bail!("--workers must be at least 1");
        }
        Ok(Self { ckpts, tasks, plan, workers })
    }
}

/// Evaluates checkpoint `dir` (step `step`) on the sampled layouts into
/// `RUN/selection/ckpt-<step>/`, with its own render mode, size and chunk execution.
fn evaluate_checkpoint(a: &Args, p: &Protocol, step: usize, dir: &Path, threads: usize) -> Result<CheckpointResult> {
    let run = crate::trainer::checkpoint::read_policy_files(dir)?.run_config;
    let render = a.render.resolve(Some(&run));
    let (source, exec) = defaults::load_policy(dir, &p.tasks, &run.eval, &a.execution)?;
    tracing::info!("checkpoint {} ({}, {threads} inference threads)", dir.display(), exec.describe());
    let out = a.run.join("selection").join(ckpt_name(step));
    let _lock = crate::outputs::claim(&out, crate::outputs::Kind::Evaluation, "--run")?;
    let settings = Launch {
        source: &source,
        checkpoint: Some((dir, &run)),
        plan: p.plan.clone(),
        workers: p.workers,
        fast_render: render.fast,
        lean_render: render.lean,
        render_size: render.size,
        sim_loop: a.sim.sim_loop,
        execution: Some(exec),
        starts: Some(format!("sampled (seed {})", a.seed)),
        save_video: 0,
        out: out.clone(),
        retry_errors: a.retry_errors,
        shard: None,
    }
    .settings()?;
    let r = evaluate(&settings, &source, &groups::for_checkpoint(dir, &run))?;
    let records: Vec<_> = EpisodeLog::open(&out.join("episodes.jsonl"))?.records().into_values().collect();
    let row = CheckpointResult::from_summary(step, &ckpt_name(step), &r.summary, &records);
    println!(
        "step {step}: {} new episodes, {} already recorded; mean success {}%",
        r.report.new_episodes,
        r.skipped,
        crate::eval::summary::pct(row.mean_success)
    );
    Ok(row)
}

/// `RUN/selection.json` and `RUN/selection.md` (printed); the best is left out while an
/// episode is missing.
fn write_selection(a: &Args, p: &Protocol, rows: Vec<CheckpointResult>) -> Result<Selection> {
    let best = if incomplete(&rows) == 0 { pick_best(&rows) } else { None };
    let sel = Selection {
        version: SELECTION_VERSION,
        run: a.run.display().to_string(),
        tasks: p.tasks.iter().map(|t| t.id()).collect(),
        episodes: a.episodes,
        seed: a.seed,
        step_limit: p.plan.step_limit.to_string(),
        starts: p.plan.describe_starts(),
        rule: TIE_RULE.into(),
        checkpoints: rows,
        best,
    };
    write_json(&a.run.join("selection.json"), &sel)?;
    let md = sel.to_markdown();
    write_atomic(&a.run.join("selection.md"), md.as_bytes())?;
    println!("{md}");
    Ok(sel)
}

/// Planned episodes of `rows` that did not run.
fn incomplete(rows: &[CheckpointResult]) -> usize {
    rows.iter().map(|r| r.failed + r.missing).sum()
}

/// Points `RUN/best` at the selected checkpoint; fails when episodes are missing or no
/// checkpoint finished one.
fn write_best(run: &Path, sel: &Selection) -> Result<()> {
    let incomplete = incomplete(&sel.checkpoints);
    if incomplete > 0 {
        bail!(
            "{incomplete} planned episodes did not run (see {}); `best` not written. Rerun with --retry-errors",
            run.join("selection").display()
        );
    }
    match sel.best {
        Some(step) => {
            write_pointer(run, "best", step)?;
            println!(
                "wrote {} -> {} (vla eval --checkpoint {})",
                run.join("best").display(),
                ckpt_name(step),
                run.join("best").display()
            );
        }
        None => bail!("no checkpoint finished an episode; `best` not written"),
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn checkpoints_are_listed_by_step_and_cut_to_the_last_n() {
        let d = tempfile::tempdir().unwrap();
        for s in [300, 100, 2000] {
            let c = d.path().join(ckpt_name(s));
            std::fs::create_dir_all(&c).unwrap();
            std::fs::write(c.join("model.safetensors"), b"x").unwrap();
        }
        std::fs::create_dir_all(d.path().join("ckpt-00000050")).unwrap(); // no weights
        std::fs::create_dir_all(d.path().join("selection")).unwrap();
        let steps = |l| list_checkpoints(d.path(), l).unwrap().into_iter().map(|c| c.0).collect::<Vec<_>>();
        assert_eq!(steps(None), vec![100, 300, 2000]);
        assert_eq!(steps(Some(2)), vec![300, 2000]);
        assert_eq!(steps(Some(9)), vec![100, 300, 2000]);
        assert!(list_checkpoints(&d.path().join("nope"), None).is_err());
    }
}
