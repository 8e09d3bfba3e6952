//! Runs the pending episodes of a plan in a [`sim::Pool`] of `vla sim-worker` processes
//! (rendering is geometry-bound on llvmpipe, so parallel scenes need processes; the pool keeps a
//! worker on its task and prefers jobs of the task it has open). The policy runs in this
//! process, shared by the threads. For sampled-layout episodes (`vla select`) the worker's seat
//! also caches the open task's official layouts, to refuse look-alikes of them.
//!
//! Failures never stop the evaluation: an episode whose simulator, worker or policy raised is
//! recorded with its error; after anything but a rejected input the worker is dropped and a
//! fresh one is spawned for the next episode. Every record is appended to `episodes.jsonl` as
//! soon as the episode ends, so a killed run resumes where it stopped.
use super::error::{EvalError, Result};
use super::plan::Start;
use super::plan::{EpisodeKey, Job, Plan};
use super::policy::PolicySource;
use super::record::{EpisodeLog, EpisodeRecord};
use super::rollout::{run_rollout, Rollout, RolloutSpec, StartSpec};
use super::video::{video_name, write_gif, FRAME_STRIDE};
use crate::layouts::{official_layouts, Layout};
use data::analysis::phases::ApproachRule;
use indicatif::{ProgressBar, ProgressStyle};
use sim::{Env, EnvOptions, Finished, Pool, Processes, Scene};
use std::collections::HashSet;
use std::path::PathBuf;
use std::time::Instant;

#[derive(Debug, Clone)]
pub struct RunOptions {
    /// The program serving `sim-worker` (the `vla` binary).
    pub worker_exe: PathBuf,
    pub workers: usize,
    pub env: EnvOptions,
    pub rule: ApproachRule,
    /// Record GIFs of the first N planned episodes of each task.
    pub save_video: usize,
    /// Output directory (videos go to `<out>/videos`).
    pub out: PathBuf,
}

/// What this run did (not counting episodes recorded by earlier runs).
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RunReport {
    pub new_episodes: usize,
    pub errors: usize,
    pub successes: usize,
    pub steps: usize,
    pub policy_s: f64,
    /// Policy forward passes (VLA episodes only).
    #[serde(default)]
    pub queries: usize,
    pub env_s: f64,
    pub wall_s: f64,
    pub workers: usize,
    /// Worker processes started (one per task switch, plus replacements after errors).
    pub worker_spawns: usize,
}

/// Keys whose episodes are filmed: the first `n` planned episodes of every task.
pub fn video_keys(plan: &Plan, n: usize) -> HashSet<EpisodeKey> {
    let mut out = HashSet::new();
    for ti in 0..plan.tasks.len() {
        out.extend(plan.jobs.iter().filter(|j| j.task == ti).take(n).map(|j| plan.key(j)));
    }
    out
}

/// What every episode reads.
struct Shared<'a> {
    plan: &'a Plan,
    source: &'a dyn PolicySource,
    opts: &'a RunOptions,
    film: HashSet<EpisodeKey>,
}

/// A worker's seat; its cache holds (once a sampled episode asked for them) the open task's
/// official layouts.
type Seat<'a> = sim::Seat<'a, Processes, Vec<Layout>>;

fn attempt(sh: &Shared<'_>, seat: &mut Seat<'_>, job: &Job, film: bool) -> Result<Rollout> {
    let task = sh.plan.tasks[job.task];
    let (env, official) = seat.env_and_cache()?;
    if job.start == Start::Sampled && official.is_none() {
        *official = Some(official_layouts(env)?);
    }
    let primary = env.info().primary_object().unwrap_or(task.primary_object).to_string();
    let mut policy = sh.source.episode(task, job.seed, job.episode)?;
    let id = task.id();
    let start = match job.start {
        Start::Init(i) => StartSpec::Init(i),
        Start::Sampled => StartSpec::Sampled {
            seed: job.seed,
            task: &id,
            episode: job.episode,
            official: official.as_deref().unwrap_or_default(),
        },
    };
    let spec = RolloutSpec {
        start,
        max_steps: job.max_steps,
        primary: &primary,
        rule: sh.opts.rule,
        frame_stride: if film { FRAME_STRIDE } else { 0 },
    };
    run_rollout(env, policy.as_mut(), &spec)
}

/// Runs one episode in `seat` and records it, an error included.
fn episode(sh: &Shared<'_>, seat: &mut Seat<'_>, job: &Job) -> EpisodeRecord {
    let task = sh.plan.tasks[job.task];
    let key = sh.plan.key(job);
    let film = sh.film.contains(&key);
    let id = seat.worker_id();
    let t0 = Instant::now();
    let result = attempt(sh, seat, job, film);
    let mut rec = EpisodeRecord {
        task: key.task.clone(),
        seed: job.seed,
        episode: job.episode,
        init: job.start.init(),
        layout_seed: None,
        success: false,
        steps: 0,
        max_steps: job.max_steps,
        approach_reached: false,
        approach_step: None,
        approach_closest_m: None,
        object_moved_step: None,
        grasp_step: None,
        outcome: None,
        error: None,
        worker: id,
        wall_s: 0.0,
        policy_s: 0.0,
        env_s: 0.0,
        queries: None,
        video: None,
    };
    match result {
        Ok(r) => {
            rec.success = r.success;
            rec.steps = r.steps;
            rec.approach_reached = r.approach_step.is_some();
            rec.approach_step = r.approach_step;
            rec.approach_closest_m = r.approach_closest_m.map(|d| (d * 1e4).round() / 1e4);
            rec.object_moved_step = r.object_moved_step;
            rec.grasp_step = r.grasp_step;
            rec.outcome = Some(r.outcome());
            rec.policy_s = r.policy_s;
            rec.env_s = r.env_s;
            rec.queries = r.queries;
            rec.layout_seed = r.layout_seed;
            if film && !r.frames.is_empty() {
                let dir = sh.opts.out.join("videos");
                let name = video_name(task.name, job.seed, job.episode, r.success);
                let written = std::fs::create_dir_all(&dir).map_err(EvalError::io(&dir)).and_then(|_| {
                    write_gif(&dir.join(&name), &r.frames, sh.opts.env.image_size, (FRAME_STRIDE * 5) as u16)
                });
                match written {
                    Ok(()) => rec.video = Some(format!("videos/{name}")),
                    Err(e) => tracing::warn!("video of {} seed {} episode {}: {e}", key.task, job.seed, job.episode),
                }
            }
        }
        Err(e) => {
            tracing::warn!(worker = id, task = %key.task, seed = job.seed, episode = job.episode, "episode failed to run: {e}");
            if e.needs_fresh_worker() {
                seat.discard();
            }
            rec.error = Some(e.to_string());
        }
    }
    rec.wall_s = t0.elapsed().as_secs_f64();
    rec
}

/// Runs `jobs` (the pending part of `plan`), appending every episode to `log` as it ends.
pub fn run_jobs(
    plan: &Plan,
    jobs: Vec<Job>,
    source: &dyn PolicySource,
    log: &EpisodeLog,
    opts: &RunOptions,
) -> Result<RunReport> {
    if opts.workers == 0 {
        return Err(EvalError::Plan("--workers must be at least 1".into()));
    }
    let pool = Pool::new(Processes::vla(&opts.worker_exe), opts.workers);
    let bar = ProgressBar::new(jobs.len() as u64);
    if let Ok(style) =
        ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} episodes, eta {eta} — {msg}")
    {
        bar.set_style(style.progress_chars("=> "));
    }
    let sh = Shared { plan, source, opts, film: video_keys(plan, opts.save_video) };
    let mut report = RunReport { workers: pool.threads(jobs.len()), ..Default::default() };
    let jobs: Vec<(Scene, Job)> = jobs
        .into_iter()
        .map(|j| {
            let task = plan.tasks[j.task];
            (Scene::new(task.scene_suite(), task.name, opts.env.clone()), j)
        })
        .collect();
    let t0 = Instant::now();
    let mut progress = crate::progress::Progress::new("eval", "episodes", 0, jobs.len(), 25);
    let ran = pool.run(
        jobs,
        |seat: &mut Seat<'_>, job: Job| -> Result<EpisodeRecord> { Ok(episode(&sh, seat, &job)) },
        |f: Finished<'_, EpisodeRecord>| -> Result<()> {
            let rec = f.result;
            log.append(rec)?;
            report.new_episodes += 1;
            report.errors += usize::from(rec.error.is_some());
            report.successes += usize::from(rec.success);
            report.steps += rec.steps;
            report.policy_s += rec.policy_s;
            report.env_s += rec.env_s;
            report.queries += rec.queries.unwrap_or(0);
            bar.set_message(format!(
                "{}/{} succeeded, {} errors",
                report.successes, report.new_episodes, report.errors
            ));
            bar.inc(1);
            progress.inc();
            Ok(())
        },
    );
    bar.finish_and_clear();
    ran?;
    report.worker_spawns = pool.spawns();
    report.wall_s = t0.elapsed().as_secs_f64();
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::plan::StepLimit;

    #[test]
    fn videos_are_the_first_planned_episodes_per_task() {
        let tasks = data::task_set::parse_task_set("core:1,2").unwrap();
        let p = Plan::new(tasks, vec![5, 6], 3, StepLimit::Fixed(10)).unwrap();
        let k = video_keys(&p, 2);
        assert_eq!(k.len(), 4);
        assert!(k.iter().all(|k| k.seed == 5 && k.episode < 2));
        assert!(video_keys(&p, 0).is_empty());
    }
}
