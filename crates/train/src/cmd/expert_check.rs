//! `vla expert-check`: runs the scripted experts from the official init states of their tasks in
//! parallel simulator workers and prints a per-task success table. Exits non-zero when a task is
//! below `--min-rate`, so it doubles as the acceptance check of the demonstration source.
//!
//! The episodes run in a [`sim::Pool`] of `vla sim-worker` processes (a worker keeps its task
//! while it has episodes of it; opening a scene costs seconds, resetting it a fraction of one),
//! or with `--workers 0` one at a time in this process.
use anyhow::{bail, Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;
use sim::expert::{expert_for, run_episode, supported_tasks, tasks_in, TaskSet};
use sim::pool::Spawn;
use sim::{Env, EnvOptions, Finished, InProcess, Pool, Processes, Reset, Scene, Seat};
use std::path::PathBuf;
use std::time::Instant;

#[derive(clap::Args, Debug, Clone)]
pub struct Args {
    /// Tasks: core, pretrain, all, or comma-separated suite/task names.
    #[arg(long, default_value = "core")]
    pub tasks: String,
    /// Episodes per task, from official init states `--first-init ..`.
    #[arg(long, default_value_t = 50)]
    pub episodes: usize,
    /// First official init state to use.
    #[arg(long, default_value_t = 0)]
    pub first_init: usize,
    /// Worker processes (0 = run in this process, one episode at a time).
    #[arg(long, default_value_t = 2)]
    pub workers: usize,
    /// Faster rendering that changes the look (reflections off).
    #[arg(long)]
    pub fast_render: bool,
    /// The lean render profile (fast render with the scene's second light off).
    #[arg(long)]
    pub lean_render: bool,
    #[arg(long, default_value_t = 128)]
    pub image_size: usize,
    #[command(flatten)]
    pub sim: super::sim_flags::SimLoopArgs,
    /// Step limit of one expert episode.
    #[arg(long, default_value_t = 600)]
    pub max_steps: usize,
    /// Fail (exit non-zero) when a task's success rate is below this.
    #[arg(long, default_value_t = 0.9)]
    pub min_rate: f64,
    /// Base of the per-episode expert seeds.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Print every episode (phases with their start steps) as it finishes.
    #[arg(long)]
    pub verbose: bool,
    /// Also write the per-episode results here as JSON.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

#[derive(Debug, Clone)]
struct Job {
    task: usize,
    init: usize,
}

#[derive(Debug, Clone, Serialize)]
struct EpisodeResult {
    suite: String,
    task: String,
    init: usize,
    seed: u64,
    success: bool,
    finished: bool,
    steps: usize,
    grasp_step: Option<usize>,
    wall_s: f64,
    error: Option<String>,
    phases: Vec<(String, usize)>,
    /// Final positions of the task's objects of interest (object, then target).
    final_positions: Vec<(String, [f64; 3])>,
}

/// The tasks a `--tasks` value names.
fn parse_tasks(spec: &str) -> Result<Vec<(String, String)>> {
    let own = |v: Vec<(&str, &str)>| v.into_iter().map(|(s, t)| (s.to_string(), t.to_string())).collect();
    match spec.trim() {
        "core" => Ok(own(tasks_in(TaskSet::Core))),
        "pretrain" => Ok(own(tasks_in(TaskSet::Pretrain))),
        "all" => Ok(own(supported_tasks())),
        core if core.starts_with("core:") => {
            let tasks = data::task_set::parse_task_set(core).with_context(|| "--tasks".to_string())?;
            data::task_set::ensure_unperturbed(&tasks, core).context("--tasks")?;
            Ok(tasks.iter().map(|t| (t.suite.as_str().to_string(), t.name.to_string())).collect())
        }
        list => {
            let mut out = Vec::new();
            for item in list.split(',').map(str::trim).filter(|s| !s.is_empty()) {
                match item.split_once('/') {
                    Some((s, t)) => out.push((s.to_string(), t.to_string())),
                    None => {
                        let hits: Vec<_> = supported_tasks().into_iter().filter(|(_, t)| *t == item).collect();
                        match hits.as_slice() {
                            [(s, t)] => out.push((s.to_string(), t.to_string())),
                            [] => bail!(
                                "--tasks: no supported task named {item:?} (give suite/task, or core, pretrain, all)"
                            ),
                            _ => bail!("--tasks: {item:?} is ambiguous; give it as suite/task"),
                        }
                    }
                }
            }
            if out.is_empty() {
                bail!("--tasks {spec:?} names no task");
            }
            Ok(out)
        }
    }
}

/// Seed of one episode: a function of `--seed`, the task's name and the init state only, so an
/// episode can be re-run alone (`--tasks <it> --first-init <i> --episodes 1`) with the same noise.
fn episode_seed(base: u64, suite: &str, task: &str, init: usize) -> u64 {
    // FNV-1a over "suite/task": stable across runs and platforms.
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in suite.bytes().chain(std::iter::once(b'/')).chain(task.bytes()) {
        h = (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3);
    }
    h ^ base.wrapping_mul(1_000_003) ^ (init as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15)
}

type Outcome = (sim::expert::Episode, Vec<(String, [f64; 3])>);

fn run_one(env: &mut dyn Env, suite: &str, task: &str, job: &Job, a: &Args) -> (sim::Result<Outcome>, u64) {
    let seed = episode_seed(a.seed, suite, task, job.init);
    let r = expert_for(suite, task, seed).and_then(|mut ex| {
        let ep = run_episode(env, ex.as_mut(), &Reset::Init(job.init), a.max_steps, false)?;
        let mut at = Vec::new();
        for name in env.info().obj_of_interest.clone() {
            at.push((name.clone(), env.object_pose(&name)?.pos));
        }
        Ok((ep, at))
    });
    (r, seed)
}

/// One episode in `seat`'s worker. An episode the simulator failed counts as a failure (its
/// worker is replaced); a rejected input or a worker that cannot start ends the run.
fn episode<S: Spawn>(
    seat: &mut Seat<'_, S, ()>,
    tasks: &[(String, String)],
    job: &Job,
    a: &Args,
) -> Result<EpisodeResult>
where
    S::Worker: Env,
{
    let (suite, task) = &tasks[job.task];
    let id = seat.worker_id();
    let e = seat.env().with_context(|| {
        if a.workers == 0 {
            format!("opening {suite}/{task}")
        } else {
            format!("worker {id}: opening {suite}/{task}")
        }
    })?;
    let t = Instant::now();
    let (r, seed) = run_one(e, suite, task, job, a);
    let mut res = EpisodeResult {
        suite: suite.clone(),
        task: task.clone(),
        init: job.init,
        seed,
        success: false,
        finished: false,
        steps: 0,
        grasp_step: None,
        wall_s: t.elapsed().as_secs_f64(),
        error: None,
        phases: Vec::new(),
        final_positions: Vec::new(),
    };
    match r {
        Ok((ep, at)) => {
            res.final_positions = at;
            res.success = ep.success;
            res.finished = ep.finished;
            res.steps = ep.steps;
            res.grasp_step = ep.grasp_step;
            res.phases = ep.phases.iter().map(|(n, s)| (n.to_string(), *s)).collect();
        }
        Err(err) => {
            // A crashed or hung worker is replaced; the episode counts as a failure.
            tracing::warn!(worker = id, task = %task, init = job.init, "episode failed: {err}");
            if let sim::SimError::Invalid(_) = err {
                return Err(err.into());
            }
            res.error = Some(err.to_string());
            seat.discard();
        }
    }
    Ok(res)
}

/// The `--verbose` line of an episode.
fn episode_line(res: &EpisodeResult) -> String {
    let phases: Vec<String> = res.phases.iter().map(|(n, s)| format!("{n}@{s}")).collect();
    let at: Vec<String> =
        res.final_positions.iter().map(|(n, p)| format!("{n} ({:.3}, {:.3}, {:.3})", p[0], p[1], p[2])).collect();
    format!(
        "{} init {:2}: {} in {} steps ({:.1} s){} [{}] final: {}",
        res.task,
        res.init,
        if res.success { "success" } else { "FAIL" },
        res.steps,
        res.wall_s,
        res.error.as_ref().map(|e| format!(" error: {e}")).unwrap_or_default(),
        phases.join(" "),
        at.join(", ")
    )
}

/// Runs every job in `pool`, reporting each episode on `bar` as it ends; results in job order.
fn check<S: Spawn>(
    pool: &Pool<S>,
    tasks: &[(String, String)],
    jobs: Vec<Job>,
    a: &Args,
    opts: &EnvOptions,
    bar: &ProgressBar,
) -> Result<Vec<EpisodeResult>>
where
    S::Worker: Env,
{
    let jobs: Vec<(Scene, Job)> = jobs
        .into_iter()
        .map(|j| {
            let (suite, task) = &tasks[j.task];
            (Scene::new(suite.as_str(), task.as_str(), opts.clone()), j)
        })
        .collect();
    let mut ok = 0;
    pool.run(
        jobs,
        |seat: &mut Seat<'_, S, ()>, job: Job| episode(seat, tasks, &job, a),
        |f: Finished<'_, EpisodeResult>| -> Result<()> {
            if a.verbose {
                let line = episode_line(f.result);
                if bar.is_hidden() {
                    println!("{line}"); // println on a hidden bar (no terminal) would drop the line
                } else {
                    bar.println(line);
                }
            }
            bar.inc(1);
            ok += usize::from(f.result.success);
            bar.set_message(format!("{ok}/{} succeeded", f.done));
            Ok(())
        },
    )
}

#[derive(Debug, Default)]
struct Row {
    episodes: usize,
    successes: usize,
    errors: usize,
    steps: usize,
    wall_s: f64,
}

fn write_json(path: &PathBuf, results: &[EpisodeResult]) -> Result<()> {
    let tmp = path.with_extension("json.tmp");
    let text = serde_json::to_string_pretty(results)?;
    std::fs::write(&tmp, text).with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("renaming {} to {}", tmp.display(), path.display()))?;
    Ok(())
}

pub fn run(a: Args) -> Result<()> {
    let tasks = parse_tasks(&a.tasks)?;
    for (s, t) in &tasks {
        expert_for(s, t, 0)?; // unsupported tasks fail here, before any worker starts
    }
    if a.episodes == 0 {
        bail!("--episodes must be at least 1");
    }
    let opts = EnvOptions {
        image_size: a.image_size,
        fast_render: a.fast_render || a.lean_render,
        lean_render: a.lean_render,
        sim_loop: a.sim.sim_loop,
        ..Default::default()
    };
    let jobs: Vec<Job> = (0..tasks.len())
        .flat_map(|task| (a.first_init..a.first_init + a.episodes).map(move |init| Job { task, init }))
        .collect();
    let bar = ProgressBar::new(jobs.len() as u64);
    bar.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} episodes, eta {eta} — {msg}")
            .map_err(|e| anyhow::anyhow!("progress bar template: {e}"))?
            .progress_chars("=> "),
    );
    let t0 = Instant::now();
    let threads = a.workers.max(1);
    let results = if a.workers == 0 {
        check(&Pool::new(InProcess, 1), &tasks, jobs, &a, &opts, &bar)
    } else {
        let exe = std::env::current_exe().context("locating the vla executable")?;
        check(&Pool::new(Processes::vla(exe), a.workers), &tasks, jobs, &a, &opts, &bar)
    };
    bar.finish_and_clear();
    let mut results = results?;
    results
        .sort_by(|x, y| (x.suite.as_str(), x.task.as_str(), x.init).cmp(&(y.suite.as_str(), y.task.as_str(), y.init)));
    if let Some(p) = &a.out {
        write_json(p, &results)?;
    }
    let loadavg = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    println!(
        "expert check: {} tasks x {} episodes (init {}..{}), {} workers, {:.0} s, load {}",
        tasks.len(),
        a.episodes,
        a.first_init,
        a.first_init + a.episodes - 1,
        threads,
        t0.elapsed().as_secs_f64(),
        loadavg.split_whitespace().take(3).collect::<Vec<_>>().join(" ")
    );
    let below = print_table(&tasks, &results, a.min_rate);
    if !below.is_empty() {
        bail!("{} task(s) below --min-rate {}: {}", below.len(), a.min_rate, below.join(", "));
    }
    Ok(())
}

/// Prints the per-task table (successes, rate, mean steps and seconds per episode, errors) and
/// a total; returns the tasks whose success rate is below `min_rate`, with their rates.
fn print_table(tasks: &[(String, String)], results: &[EpisodeResult], min_rate: f64) -> Vec<String> {
    println!("{:<90} {:>7} {:>6} {:>7} {:>7} {:>6}", "task", "success", "rate", "steps", "s/ep", "errors");
    let mut below = Vec::new();
    let mut all = Row::default();
    for (suite, task) in tasks {
        let mut r = Row::default();
        for x in results.iter().filter(|x| &x.suite == suite && &x.task == task) {
            r.episodes += 1;
            r.successes += usize::from(x.success);
            r.errors += usize::from(x.error.is_some());
            r.steps += x.steps;
            r.wall_s += x.wall_s;
        }
        let rate = r.successes as f64 / r.episodes.max(1) as f64;
        let name = format!("{suite}/{task}");
        println!(
            "{:<90} {:>7} {:>6.2} {:>7.1} {:>7.1} {:>6}",
            name,
            format!("{}/{}", r.successes, r.episodes),
            rate,
            r.steps as f64 / r.episodes.max(1) as f64,
            r.wall_s / r.episodes.max(1) as f64,
            r.errors
        );
        if rate < min_rate {
            below.push(format!("{name} ({rate:.2})"));
        }
        all.episodes += r.episodes;
        all.successes += r.successes;
        all.steps += r.steps;
    }
    println!(
        "{:<90} {:>7} {:>6.2} {:>7.1}",
        "total",
        format!("{}/{}", all.successes, all.episodes),
        all.successes as f64 / all.episodes.max(1) as f64,
        all.steps as f64 / all.episodes.max(1) as f64
    );
    below
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn task_specs() {
        assert_eq!(parse_tasks("core").unwrap().len(), 10);
        assert_eq!(parse_tasks("all").unwrap().len(), supported_tasks().len());
        let t = parse_tasks("libero_goal/put_the_wine_bottle_on_the_rack, put_the_cream_cheese_in_the_bowl").unwrap();
        assert_eq!(t[0], ("libero_goal".to_string(), "put_the_wine_bottle_on_the_rack".to_string()));
        assert_eq!(t[1].0, "libero_goal");
        assert!(parse_tasks("no_such_task").is_err());
        assert_eq!(
            parse_tasks("core:6").unwrap(),
            [("libero_goal".to_string(), "push_the_plate_to_the_front_of_the_stove".to_string())]
        );
        assert!(parse_tasks("core:11").is_err());
        assert!(parse_tasks(" , ").is_err());
    }

    /// `vla datagen --tasks pretrain` resolves the set in `data::tasks`, the experts live in
    /// `sim`'s registry: every task of the set must have an expert (the spatial top-drawer task
    /// had none, and the pretraining datagen stopped at it).
    #[test]
    fn the_data_task_sets_and_the_expert_registry_agree() {
        let name = |t: &data::tasks::Task| (t.suite.as_str().to_string(), t.name.to_string());
        let core: Vec<_> = data::tasks::CORE_TASKS.iter().map(|c| name(&c.task)).collect();
        let mut pretrain: Vec<_> = data::tasks::pretrain_tasks().map(name).collect();
        assert_eq!(core, parse_tasks("core").unwrap());
        assert_eq!(pretrain.len(), 20);
        let mut experts = parse_tasks("pretrain").unwrap();
        experts.sort();
        pretrain.sort();
        assert_eq!(experts, pretrain, "the pretraining set and the registry's Pretrain entries differ");
    }

    #[test]
    fn seeds_differ_per_episode_and_do_not_depend_on_the_task_list() {
        let mut seen = std::collections::HashSet::new();
        for (s, t) in supported_tasks() {
            for init in 0..50 {
                assert!(seen.insert(episode_seed(7, s, t, init)), "{s}/{t} {init}");
            }
        }
        assert_eq!(episode_seed(0, "libero_goal", "a", 3), episode_seed(0, "libero_goal", "a", 3));
        assert_ne!(episode_seed(0, "libero_goal", "a", 3), episode_seed(1, "libero_goal", "a", 3));
    }
}
