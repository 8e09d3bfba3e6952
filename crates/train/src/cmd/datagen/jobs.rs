//! The demos `vla datagen` still has to make, and making one: the plan skips merged task files
//! that hold enough demos, unpacks those that hold fewer to grow them ([`super::grow`]), skips
//! finished part files (refusing part directories recorded with other settings), and each
//! job runs in a [`sim::Pool`] worker that keeps its task's scene and official layouts, trying
//! up to `--max-attempts` rollouts ([`super::rollout`]) before the task is given up.
use super::rollout::{header_for, rollout, Attempt};
use super::{attempt_seed, part_dir, task_file, Args};
use anyhow::{bail, Context, Result};
use data::format::{DatasetReader, PartDir};
use data::tasks::Task;
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;
use sim::{EnvOptions, Finished, Pool, Processes, Scene, Seat};
use std::collections::HashSet;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use crate::layouts::{official_layouts, Layout};

/// One demo to make: slot `slot` of `task`.
#[derive(Debug, Clone)]
pub(super) struct Job {
    task: &'static Task,
    slot: usize,
}

/// What happened to one task's demos in this run (printed, and kept in `datagen-last-run.json`).
#[derive(Debug, Default, Clone, Serialize)]
pub(super) struct TaskTally {
    pub task: String,
    pub demos: usize,
    pub attempts: usize,
    pub failed_rollouts: usize,
    pub refused_official_layouts: usize,
    pub frames: usize,
    /// The demo slot whose every attempt failed (the task was given up there).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gave_up_at_demo: Option<usize>,
}

/// The demos still to make, with a tally per task.
pub(super) struct Plan {
    pub jobs: Vec<Job>,
    /// Demos already merged or in finished part files.
    pub done_already: usize,
    pub tallies: Vec<TaskTally>,
}

/// The jobs of `tasks` (with `counts` demos each) not done yet under `a.out`.
pub(super) fn plan(a: &Args, tasks: &[&'static Task], counts: &[usize]) -> Result<Plan> {
    let mut jobs = Vec::new();
    let mut done_already = 0usize;
    let mut tallies: Vec<TaskTally> = Vec::new();
    for (task, &n) in tasks.iter().zip(counts) {
        tallies.push(TaskTally { task: task.id(), ..Default::default() });
        let file = task_file(&a.out, task);
        if file.exists() {
            let r = DatasetReader::open(&file).with_context(|| format!("reading {}", file.display()))?;
            let k = r.num_demos();
            if k >= n {
                if k > n {
                    tracing::warn!("{}: holds {k} demos, more than the {n} asked for; kept as it is", file.display());
                }
                done_already += n;
                continue;
            }
            super::grow::unpack_for_growth(a, task, &r, n)?;
        }
        let parts = PartDir::create(part_dir(&a.out, task))?;
        parts.remove_stale_tmp()?;
        check_resume_settings(&parts, a)?;
        for slot in 0..n {
            if parts.is_finished(slot) {
                done_already += 1;
            } else {
                jobs.push(Job { task, slot });
            }
        }
    }
    Ok(Plan { jobs, done_already, tallies })
}

/// Runs the plan's jobs in `a.workers` simulator workers with a progress bar over `total`
/// demos; returns the demos made and the tallies.
pub(super) fn make_demos(
    a: &Args,
    tasks: &[&'static Task],
    p: Plan,
    total: usize,
    exe: PathBuf,
    opts: &EnvOptions,
) -> Result<(usize, Vec<TaskTally>)> {
    let bar = ProgressBar::new(total as u64).with_position(p.done_already as u64);
    bar.set_style(ProgressStyle::with_template("{bar:40} {pos}/{len} demos {elapsed_precise} eta {eta} {msg}")?);
    let pool = Pool::new(Processes::vla(exe), a.workers);
    let jobs: Vec<(Scene, Job)> =
        p.jobs.into_iter().map(|j| (Scene::new(j.task.suite.as_str(), j.task.name, opts.clone()), j)).collect();
    let tally = Mutex::new(p.tallies);
    let given_up: Mutex<HashSet<&str>> = Mutex::new(HashSet::new());
    let mut new_demos = 0usize;
    let mut progress = crate::progress::Progress::new("datagen", "demos", p.done_already, total, 10);
    let ran = pool.run(
        jobs,
        |seat: &mut Seat<'_, Processes, Vec<Layout>>, job: Job| demo(seat, &job, tasks, &tally, &given_up, a),
        |f: Finished<'_, Option<&Task>>| -> Result<()> {
            if let Some(task) = f.result {
                new_demos += 1;
                bar.inc(1);
                bar.set_message(task.name.chars().take(40).collect::<String>());
                progress.inc();
            }
            Ok(())
        },
    );
    bar.finish();
    ran?;
    let tallies = tally.into_inner().map_err(|_| anyhow::anyhow!("poisoned"))?;
    Ok((new_demos, tallies))
}

/// Demo `job.slot` of its task: up to `--max-attempts` rollouts, the first kept one written as
/// its part file. Returns the task when a demo was made; a task whose every attempt failed is
/// given up (its jobs not started yet are skipped).
fn demo(
    seat: &mut Seat<'_, Processes, Vec<Layout>>,
    job: &Job,
    tasks: &[&'static Task],
    tally: &Mutex<Vec<TaskTally>>,
    given_up: &Mutex<HashSet<&str>>,
    a: &Args,
) -> Result<Option<&'static Task>> {
    if given_up.lock().map_err(|_| anyhow::anyhow!("poisoned"))?.contains(job.task.name) {
        return Ok(None);
    }
    let ti = tasks.iter().position(|t| t.name == job.task.name).unwrap_or(0);
    let id = seat.worker_id();
    for attempt in 0..a.max_attempts {
        let seed = attempt_seed(a.seed, job.task, job.slot, attempt);
        let (env, official) =
            seat.env_and_cache().with_context(|| format!("opening {} in worker {id}", job.task.id()))?;
        if official.is_none() {
            *official = Some(official_layouts(env)?);
        }
        let official = official.as_deref().unwrap_or_default();
        let header = header_for(&*env);
        let r = rollout(env, official, job.task, seed, a)?;
        let mut t = tally.lock().map_err(|_| anyhow::anyhow!("tally poisoned"))?;
        t[ti].attempts += 1;
        match r {
            Attempt::Kept(d) => {
                t[ti].demos += 1;
                t[ti].frames += d.len();
                drop(t);
                PartDir::create(part_dir(&a.out, job.task))?.write(job.slot, &header, &d)?;
                return Ok(Some(job.task));
            }
            Attempt::Failed => t[ti].failed_rollouts += 1,
            Attempt::RefusedOfficialLayout => t[ti].refused_official_layouts += 1,
        }
    }
    tracing::warn!(
        "{}: no successful expert rollout for demo {} in {} attempts; giving up on this task",
        job.task.id(),
        job.slot,
        a.max_attempts
    );
    tally.lock().map_err(|_| anyhow::anyhow!("tally poisoned"))?[ti].gave_up_at_demo = Some(job.slot);
    given_up.lock().map_err(|_| anyhow::anyhow!("poisoned"))?.insert(job.task.name);
    Ok(None)
}

/// Refuses to resume a part directory whose demos were recorded with another wrist setting or
/// another `--dart` sigma (the merged file would mix demos with and without
/// `obs/eye_in_hand_rgb`, or noise levels; each DART demo records its `dart_sigma`).
fn check_resume_settings(parts: &PartDir, a: &Args) -> Result<()> {
    let Some(&first) = parts.finished()?.first() else { return Ok(()) };
    check_settings(&parts.open(first)?, parts.dir(), a)
}

/// Refuses demos (the first of `r`, stored under `what`) recorded with another wrist setting or
/// `--dart` sigma or `--layout-margin` than this run's.
pub(super) fn check_settings(r: &DatasetReader, what: &Path, a: &Args) -> Result<()> {
    let (wrist, sigma) = (!a.no_wrist, a.dart);
    let had = r.wrist_size(0)?.is_some();
    if had != wrist {
        bail!(
            "{} holds demos recorded {} the wrist camera; resume with{} --no-wrist, or remove it",
            what.display(),
            if had { "with" } else { "without" },
            if had { "out" } else { "" }
        );
    }
    let extra = r.demo_extra(0)?;
    let had = super::dart_replay::float_attr(&extra, "dart_sigma", 0.0);
    if (had - sigma).abs() > 1e-12 {
        bail!("{} holds demos recorded with --dart {had}; resume with --dart {had}, or remove it", what.display());
    }
    let had = super::dart_replay::float_attr(&extra, super::LAYOUT_MARGIN_ATTR, 0.0);
    if (had - a.layout_margin).abs() > 1e-12 {
        bail!(
            "{} holds demos recorded with --layout-margin {had}; use --layout-margin {had}, or another --out",
            what.display()
        );
    }
    Ok(())
}
