//! Runs the pending episodes of a plan on worker threads, one `vla sim-worker` process each
//! (rendering is geometry-bound on llvmpipe, so parallel scenes need processes). A thread keeps
//! its worker while consecutive episodes belong to the same task (opening a scene costs seconds,
//! a reset a fraction of one) and prefers jobs of the task it has open. The policy runs in this
//! process, shared by the threads. For sampled-layout episodes (`vla select`) the thread also
//! keeps the open task's official layouts, to refuse look-alikes of them.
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
use sim::{Env, EnvOptions, RemoteEnv};
use std::collections::{HashSet, VecDeque};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Mutex;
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

/// Takes the next job, preferring one of the task this thread has open.
fn take_job(queue: &Mutex<VecDeque<Job>>, current: Option<usize>) -> Option<Job> {
    let mut q = queue.lock().ok()?;
    if let Some(t) = current {
        if let Some(i) = q.iter().position(|j| j.task == t) {
            return q.remove(i);
        }
    }
    q.pop_front()
}

/// Keys whose episodes are filmed: the first `n` planned episodes of every task.
pub fn video_keys(plan: &Plan, n: usize) -> HashSet<EpisodeKey> {
    let mut out = HashSet::new();
    for ti in 0..plan.tasks.len() {
        out.extend(plan.jobs.iter().filter(|j| j.task == ti).take(n).map(|j| plan.key(j)));
    }
    out
}

struct Shared<'a> {
    plan: &'a Plan,
    source: &'a dyn PolicySource,
    log: &'a EpisodeLog,
    opts: &'a RunOptions,
    queue: Mutex<VecDeque<Job>>,
    film: HashSet<EpisodeKey>,
    report: Mutex<RunReport>,
    abort: AtomicBool,
    bar: ProgressBar,
}

/// A worker thread's open scene: the task index, its worker, and (once a sampled episode asked
/// for them) the task's official layouts.
type Slot = Option<(usize, RemoteEnv, Option<Vec<Layout>>)>;

fn attempt(sh: &Shared<'_>, id: usize, slot: &mut Slot, job: &Job, film: bool) -> Result<Rollout> {
    let task = sh.plan.tasks[job.task];
    if slot.as_ref().map(|s| s.0) != Some(job.task) {
        // Reuse the worker process for the next task (the interpreter start and LIBERO imports
        // cost seconds); a worker that cannot reopen is replaced by a fresh one.
        let reopened = match slot.take() {
            Some((_, mut env, _)) => match env.reopen(task.suite.as_str(), task.name, &sh.opts.env) {
                Ok(()) => Some(env),
                Err(e) => {
                    tracing::warn!("worker {id}: reopening {} failed ({e}); starting a new worker", task.id());
                    None
                }
            },
            None => None,
        };
        let env = match reopened {
            Some(env) => env,
            None => {
                if let Ok(mut r) = sh.report.lock() {
                    r.worker_spawns += 1;
                }
                RemoteEnv::spawn(
                    &sh.opts.worker_exe,
                    &["sim-worker"],
                    id,
                    task.suite.as_str(),
                    task.name,
                    &sh.opts.env,
                )?
            }
        };
        *slot = Some((job.task, env, None));
    }
    let Some((_, env, official)) = slot.as_mut() else {
        return Err(EvalError::Plan("worker environment missing".into()));
    };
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

fn worker(sh: &Shared<'_>, id: usize) -> Result<()> {
    let mut slot: Slot = None;
    while !sh.abort.load(Ordering::Relaxed) {
        let Some(job) = take_job(&sh.queue, slot.as_ref().map(|s| s.0)) else { break };
        let task = sh.plan.tasks[job.task];
        let key = sh.plan.key(&job);
        let film = sh.film.contains(&key);
        let t0 = Instant::now();
        let result = attempt(sh, id, &mut slot, &job, film);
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
                        Err(e) => {
                            tracing::warn!("video of {} seed {} episode {}: {e}", key.task, job.seed, job.episode)
                        }
                    }
                }
            }
            Err(e) => {
                tracing::warn!(worker = id, task = %key.task, seed = job.seed, episode = job.episode, "episode failed to run: {e}");
                if e.needs_fresh_worker() {
                    slot = None;
                }
                rec.error = Some(e.to_string());
            }
        }
        rec.wall_s = t0.elapsed().as_secs_f64();
        if let Err(e) = sh.log.append(&rec) {
            sh.abort.store(true, Ordering::Relaxed);
            return Err(e);
        }
        if let Ok(mut r) = sh.report.lock() {
            r.new_episodes += 1;
            r.errors += usize::from(rec.error.is_some());
            r.successes += usize::from(rec.success);
            r.steps += rec.steps;
            r.policy_s += rec.policy_s;
            r.env_s += rec.env_s;
            r.queries += rec.queries.unwrap_or(0);
            sh.bar.set_message(format!("{}/{} succeeded, {} errors", r.successes, r.new_episodes, r.errors));
        }
        sh.bar.inc(1);
    }
    Ok(())
}

/// Runs `jobs` (the pending part of `plan`), appending every episode to `log`.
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
    let threads = opts.workers.min(jobs.len().max(1));
    let bar = ProgressBar::new(jobs.len() as u64);
    if let Ok(style) =
        ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} episodes, eta {eta} — {msg}")
    {
        bar.set_style(style.progress_chars("=> "));
    }
    let sh = Shared {
        plan,
        source,
        log,
        opts,
        queue: Mutex::new(jobs.into()),
        film: video_keys(plan, opts.save_video),
        report: Mutex::new(RunReport { workers: threads, ..Default::default() }),
        abort: AtomicBool::new(false),
        bar,
    };
    let t0 = Instant::now();
    let results: Vec<Result<()>> = std::thread::scope(|s| {
        let hs: Vec<_> = (0..threads)
            .map(|id| {
                let sh = &sh;
                s.spawn(move || worker(sh, id))
            })
            .collect();
        hs.into_iter()
            .map(|h| h.join().unwrap_or_else(|_| Err(EvalError::Plan("an evaluation thread panicked".into()))))
            .collect()
    });
    sh.bar.finish_and_clear();
    for r in results {
        r?;
    }
    let mut report = sh.report.into_inner().map_err(|_| EvalError::Plan("report lock poisoned".into()))?;
    report.wall_s = t0.elapsed().as_secs_f64();
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::plan::StepLimit;

    #[test]
    fn threads_prefer_their_open_task() {
        let j = |task, episode| Job { task, seed: 0, episode, start: Start::Init(episode), max_steps: 10 };
        let q = Mutex::new(VecDeque::from(vec![j(0, 0), j(1, 0), j(1, 1)]));
        assert_eq!(take_job(&q, Some(1)).map(|j| (j.task, j.episode)), Some((1, 0)));
        assert_eq!(take_job(&q, None).map(|j| (j.task, j.episode)), Some((0, 0)));
        assert_eq!(take_job(&q, Some(0)).map(|j| (j.task, j.episode)), Some((1, 1)));
        assert!(take_job(&q, Some(0)).is_none());
    }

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
