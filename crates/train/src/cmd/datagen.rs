//! `vla datagen`: demonstrations from the scripted experts in the real simulator, written in the
//! official LIBERO HDF5 layout (one `<task>_demo.hdf5` per task, like LIBERO's own files).
//!
//! Every demo starts from a freshly sampled layout (LIBERO's placement sampler, seeded) plus a
//! small seeded perturbation of the arm joints — never from the task's 50 official init states,
//! which are held out for closed-loop evaluation. A sampled layout whose movable objects all sit
//! within `--official-tolerance` (2 mm) of one official init state's is refused as a replay of it;
//! every kept demo stores that distance (`nearest_official_init_m`). The test cannot be looser:
//! LIBERO-Object samples each object in a ~2 cm range, so at 1 cm almost every layout of e.g. the
//! alphabet-soup task "matches" some official one (measured: 6 of 6 sampled layouts).
//! Only rollouts the environment's own success predicate accepts are kept.
//! Like LIBERO's own files, every demo records the agentview and the wrist camera
//! (`obs/eye_in_hand_rgb`, same size) unless `--no-wrist` is given; `--wrist` is still accepted
//! and does nothing. A resumed run refuses part files recorded with the other wrist setting.
//! Each finished demo is its own part file (atomic rename), so a killed run continues where it
//! stopped; parts are merged into the task file when all its demos exist.
//! The demos run in a [`sim::Pool`] of `vla sim-worker` processes, each worker keeping its task
//! (and the task's official layouts) while it has demos of it.
//! A task whose expert fails `--max-attempts` times in a row on one demo is given up (its
//! remaining demos are not tried, its finished parts are kept); the other tasks still run and are
//! merged, and the command then fails naming the task.
use anyhow::{bail, Context, Result};
use data::format::{merge_parts, AttrValue, DatasetHeader, Demo, Image, ImageConvention, PartDir};
use data::task_set::{parse_counts, parse_task_set, DemoCount};
use data::tasks::Task;
use indicatif::{ProgressBar, ProgressStyle};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use sim::{Env, EnvOptions, Finished, Frames, Pool, Processes, Reset, Scene, Seat};
use std::collections::HashSet;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::Instant;

use crate::layouts::{distance_to_official, object_xy, official_layouts, Layout};

pub mod dart_replay;

/// `--joint-noise`'s default: what a demo recorded before the `joint_noise` attribute was used.
pub const DEFAULT_JOINT_NOISE: f64 = 0.02;

#[derive(clap::Args, Debug, Clone)]
pub struct Args {
    /// Task set: core, pretrain, all, core:1,4, or suite/name lists.
    #[arg(long, default_value = "core")]
    pub tasks: String,
    /// Demos per task: full, lt, lt-shuffled, or a list like 5,5,3 (one per task) or one number.
    #[arg(long, default_value = "full")]
    pub counts: String,
    #[arg(long)]
    pub out: PathBuf,
    #[arg(long, default_value_t = 2)]
    pub workers: usize,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    #[arg(long, default_value_t = 128)]
    pub image_size: usize,
    /// Do not record the wrist camera (`obs/eye_in_hand_rgb`, recorded by default as in
    /// LIBERO's files; policies with `model.use_wrist` need it).
    #[arg(long)]
    pub no_wrist: bool,
    /// Accepted for older scripts; the wrist camera is recorded by default.
    #[arg(long, hide = true, conflicts_with = "no_wrist")]
    pub wrist: bool,
    /// Faster rendering that changes the look (reflections off).
    #[arg(long)]
    pub fast_render: bool,
    /// Step limit of one expert rollout.
    #[arg(long, default_value_t = 600)]
    pub max_steps: usize,
    /// Rollouts tried per demo before giving up on the task.
    #[arg(long, default_value_t = 6)]
    pub max_attempts: usize,
    /// Standard deviation (rad) of the seeded perturbation of the 7 arm joints at the start.
    #[arg(long, default_value_t = DEFAULT_JOINT_NOISE)]
    pub joint_noise: f64,
    /// Refuse a sampled layout whose movable objects are all within this distance (m) of one
    /// official init state's.
    #[arg(long, default_value_t = 0.002)]
    pub official_tolerance: f64,
    /// DART noise injection: the simulator executes the expert's action plus Gaussian noise of
    /// this standard deviation (action units, 1 = 5 cm per step) on the translation, the demo
    /// records the expert's clean action, so it shows corrections from off-path states
    /// (`sim::expert::dart`). 0 = off. Recorded per demo as the `dart_sigma` attribute.
    #[arg(long, default_value_t = 0.0)]
    pub dart: f64,
}

#[derive(Debug, Clone)]
struct Job {
    task: &'static Task,
    slot: usize,
}

#[derive(Debug, Default, Clone, Serialize)]
struct TaskTally {
    task: String,
    demos: usize,
    attempts: usize,
    failed_rollouts: usize,
    refused_official_layouts: usize,
    frames: usize,
    /// The demo slot whose every attempt failed (the task was given up there).
    #[serde(skip_serializing_if = "Option::is_none")]
    gave_up_at_demo: Option<usize>,
}

const NOOP: [f32; 7] = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0];

/// Demo file name LIBERO uses for a task.
pub fn task_file(out: &Path, task: &Task) -> PathBuf {
    out.join(format!("{}_demo.hdf5", task.name))
}

fn part_dir(out: &Path, task: &Task) -> PathBuf {
    out.join(".parts").join(task.name)
}

/// Layout seed of attempt `attempt` at demo `slot` of `task` (`Reset::Sampled`).
pub(crate) fn attempt_seed(seed: u64, task: &Task, slot: usize, attempt: usize) -> u64 {
    let mut h = data::hash::Fnv1a::default();
    h.u64(seed);
    h.str(&task.id());
    h.u64(slot as u64);
    h.u64(attempt as u64);
    h.finish()
}

fn header_for(env: &dyn Env) -> DatasetHeader {
    let info = env.info();
    DatasetHeader {
        env_name: info.problem_name.clone(),
        problem_info: DatasetHeader::libero_problem_info(&info.problem_name, &info.bddl_language),
        bddl_file_name: info.bddl_file.clone(),
        bddl_file_content: info.bddl_content.clone(),
        env_args: serde_json::from_str(&info.env_args_json).unwrap_or(serde_json::Value::Null),
        image_convention: ImageConvention::OpenCv,
    }
}

/// Result of one rollout attempt.
enum Attempt {
    Kept(Box<Demo>),
    Failed,
    RefusedOfficialLayout,
}

fn image_of(obs: &sim::Observation) -> Result<Image> {
    Image::new(obs.image_size, obs.image_size, obs.agentview.clone()).map_err(|e| anyhow::anyhow!(e))
}

/// The start every expert rollout shares after its sampled reset: the seeded perturbation of the
/// arm joints (qpos[0..7] follow the time entry), then 5 no-op steps to let the scene settle; the
/// last one's observation (drawn with `frames`) is the demo's first. `dart_replay` repeats it.
pub(crate) fn perturb_and_settle(
    env: &mut dyn Env,
    joint_noise: f64,
    rng: &mut ChaCha8Rng,
    frames: Frames,
) -> Result<sim::Observation> {
    let mut state = env.get_state()?;
    for j in 0..7 {
        let n: f64 = rng.sample(rand_distr::StandardNormal);
        state[1 + j] += joint_noise * n;
    }
    env.set_state_with(&state, Frames::Skip)?;
    for _ in 0..4 {
        env.step_with(&NOOP, Frames::Skip)?;
    }
    Ok(env.step_with(&NOOP, frames)?.obs)
}

fn rollout(env: &mut dyn Env, official: &[Vec<[f64; 2]>], task: &Task, seed: u64, a: &Args) -> Result<Attempt> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    // Frames nobody stores are not drawn (`Frames::Skip` leaves the simulation and every later
    // frame as they were): the reset, the perturbed state, 4 of the 5 no-op steps, the final hold.
    env.reset_with(&Reset::Sampled(seed), Frames::Skip)?;
    let layout = object_xy(env)?;
    let nearest = distance_to_official(&layout, official);
    if nearest < a.official_tolerance {
        tracing::info!(
            "{}: sampled layout (seed {seed}) is within {nearest:.4} m of an official init state; refused",
            task.id()
        );
        return Ok(Attempt::RefusedOfficialLayout);
    }
    let mut obs = perturb_and_settle(env, a.joint_noise, &mut rng, Frames::Render)?;
    let mut expert = sim::expert::expert_for(task.suite.as_str(), task.name, seed)?;
    let mut d = Demo { init_state: env.get_state()?, model_file: env.model_xml()?, ..Default::default() };
    let mut wrist = Vec::new();
    for _ in 0..a.max_steps {
        if expert.finished() {
            break;
        }
        let action = expert.act(env, &obs)?;
        let executed = sim::expert::dart::perturb(action, expert.phase(), a.dart, &mut rng);
        d.states.push(env.get_state()?);
        d.agentview.push(image_of(&obs)?);
        if !a.no_wrist {
            let w = obs
                .wrist
                .as_ref()
                .context("the simulator sent no wrist frame although the wrist camera was asked for")?;
            wrist.push(Image::new(obs.image_size, obs.image_size, w.clone()).map_err(|e| anyhow::anyhow!(e))?);
        }
        d.robot_states.push(obs.robot_state());
        d.gripper_states.push(obs.gripper_qpos);
        d.joint_states.push(obs.joint_pos);
        d.ee_states.push(obs.ee_state());
        d.actions.push(action.map(f64::from)); // the label: the expert's clean action
        let out = env.step(&executed)?;
        d.rewards.push(u8::from(out.reward > 0.0));
        d.dones.push(0);
        obs = out.obs;
    }
    // Judge the final state, not a momentary one: settle, then ask the BDDL goal.
    for _ in 0..10 {
        env.step_with(&NOOP, Frames::Skip)?;
    }
    if !expert.finished() || !env.check_success()? || d.actions.is_empty() {
        let names = env.info().obj_of_interest.clone();
        let objects: Vec<String> =
            names.iter().filter_map(|o| env.object_pose(o).ok().map(|p| format!("{o} {:.3?}", p.pos))).collect();
        tracing::warn!(
            "{}: rollout (seed {seed}) failed after {} steps (expert finished: {}); final {}",
            task.id(),
            d.actions.len(),
            expert.finished(),
            objects.join(", ")
        );
        return Ok(Attempt::Failed);
    }
    if let Some(last) = d.dones.last_mut() {
        *last = 1;
    }
    if !wrist.is_empty() {
        d.eye_in_hand = Some(wrist);
    }
    d.extra.insert("source_seed".into(), AttrValue::Int(seed as i64));
    d.extra.insert("flag_matches_official_init".into(), AttrValue::Bool(false));
    if nearest.is_finite() {
        d.extra.insert("nearest_official_init_m".into(), AttrValue::Float(nearest));
    }
    d.extra.insert("expert".into(), AttrValue::Text(format!("sim::expert/{}", task.name)));
    if a.dart > 0.0 {
        d.extra.insert("dart_sigma".into(), AttrValue::Float(a.dart));
    }
    d.extra.insert("joint_noise".into(), AttrValue::Float(a.joint_noise));
    Ok(Attempt::Kept(Box::new(d)))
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
fn check_resume_settings(parts: &PartDir, wrist: bool, sigma: f64) -> Result<()> {
    let Some(&first) = parts.finished()?.first() else { return Ok(()) };
    let part = parts.open(first)?;
    let had = part.wrist_size(0)?.is_some();
    if had != wrist {
        bail!(
            "{} holds demos recorded {} the wrist camera; resume with{} --no-wrist, or remove the directory",
            parts.dir().display(),
            if had { "with" } else { "without" },
            if had { "out" } else { "" }
        );
    }
    let had = match part.demo_extra(0)?.get("dart_sigma") {
        Some(AttrValue::Float(v)) => *v,
        _ => 0.0,
    };
    if (had - sigma).abs() > 1e-12 {
        bail!(
            "{} holds demos recorded with --dart {had}; resume with --dart {had}, or remove the directory",
            parts.dir().display()
        );
    }
    Ok(())
}

pub fn run(a: Args) -> Result<()> {
    anyhow::ensure!(a.workers >= 1, "--workers must be at least 1");
    let tasks = parse_task_set(&a.tasks)?;
    for t in &tasks {
        // Before any worker starts: registered tasks without a scripted expert (libero_10, ...).
        sim::expert::expert_for(t.suite.as_str(), t.name, 0).with_context(|| format!("--tasks {}", a.tasks))?;
    }
    let counts = parse_counts(&a.counts, &tasks)?;
    let counts: Vec<usize> = counts
        .iter()
        .zip(&tasks)
        .map(|(c, t)| match c {
            DemoCount::Exactly(n) => Ok(*n),
            DemoCount::All => bail!("--counts all has no meaning for datagen ({}): give a number", t.id()),
        })
        .collect::<Result<_>>()?;
    if !(a.dart.is_finite() && (0.0..=1.0).contains(&a.dart)) {
        bail!("--dart {} must be a standard deviation in action units between 0 and 1 (e.g. 0.2)", a.dart);
    }
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let exe = std::env::current_exe().context("locating the vla executable")?;
    let opts =
        EnvOptions { image_size: a.image_size, wrist: !a.no_wrist, fast_render: a.fast_render, ..Default::default() };

    let mut jobs = Vec::new();
    let mut done_already = 0usize;
    let mut tallies: Vec<TaskTally> = Vec::new();
    for (task, &n) in tasks.iter().zip(&counts) {
        tallies.push(TaskTally { task: task.id(), ..Default::default() });
        if task_file(&a.out, task).exists() {
            done_already += n;
            continue;
        }
        let parts = PartDir::create(part_dir(&a.out, task))?;
        parts.remove_stale_tmp()?;
        check_resume_settings(&parts, !a.no_wrist, a.dart)?;
        for slot in 0..n {
            if parts.is_finished(slot) {
                done_already += 1;
            } else {
                jobs.push(Job { task, slot });
            }
        }
    }
    let total: usize = counts.iter().sum();
    tracing::info!(
        "datagen: {} tasks, {total} demos ({done_already} already done), {} workers",
        tasks.len(),
        a.workers
    );
    let bar = ProgressBar::new(total as u64).with_position(done_already as u64);
    bar.set_style(ProgressStyle::with_template("{bar:40} {pos}/{len} demos {elapsed_precise} eta {eta} {msg}")?);
    let started = Instant::now();
    let pool = Pool::new(Processes::vla(exe), a.workers);
    let jobs: Vec<(Scene, Job)> =
        jobs.into_iter().map(|j| (Scene::new(j.task.suite.as_str(), j.task.name, opts.clone()), j)).collect();
    let tally = Mutex::new(tallies);
    let given_up: Mutex<HashSet<&str>> = Mutex::new(HashSet::new());
    let mut new_demos = 0usize;
    let ran = pool.run(
        jobs,
        |seat: &mut Seat<'_, Processes, Vec<Layout>>, job: Job| demo(seat, &job, &tasks, &tally, &given_up, &a),
        |f: Finished<'_, Option<&Task>>| -> Result<()> {
            if let Some(task) = f.result {
                new_demos += 1;
                bar.inc(1);
                bar.set_message(task.name.chars().take(40).collect::<String>());
            }
            Ok(())
        },
    );
    bar.finish();
    ran?;
    let tallies = tally.into_inner().map_err(|_| anyhow::anyhow!("poisoned"))?;
    // Merge every complete task into its file.
    for ((task, &n), t) in tasks.iter().zip(&counts).zip(&tallies) {
        let file = task_file(&a.out, task);
        if file.exists() || t.gave_up_at_demo.is_some() {
            continue;
        }
        let parts = PartDir::create(part_dir(&a.out, task))?;
        let finished = parts.finished()?;
        anyhow::ensure!(finished.len() >= n, "{}: {} of {n} demos finished", task.id(), finished.len());
        let header = parts.open(finished[0])?.header().clone();
        let summary = merge_parts(parts.dir(), &header, &file)?;
        std::fs::remove_dir_all(parts.dir()).ok();
        tracing::info!("{}: {} demos, {} frames", file.display(), summary.demos, summary.frames);
    }
    let _ = std::fs::remove_dir(a.out.join(".parts"));
    let secs = started.elapsed().as_secs_f64();
    let made = new_demos;
    println!("{:<75} {:>5} {:>8} {:>7} {:>7} {:>8}", "task", "demos", "attempts", "failed", "refused", "frames");
    for t in &tallies {
        println!(
            "{:<75} {:>5} {:>8} {:>7} {:>7} {:>8}",
            t.task, t.demos, t.attempts, t.failed_rollouts, t.refused_official_layouts, t.frames
        );
    }
    println!(
        "{made} new demos in {secs:.0} s ({:.1} demos/hour) with {} workers",
        made as f64 * 3600.0 / secs.max(1e-9),
        a.workers
    );
    crate::rundir::write_json(
        &a.out.join("datagen-last-run.json"),
        &serde_json::json!({
            "tasks": tallies, "new_demos": made, "seconds": secs, "workers": a.workers, "seed": a.seed,
            "image_size": a.image_size, "fast_render": a.fast_render, "wrist": !a.no_wrist, "dart_sigma": a.dart,
        }),
    )?;
    let given_up: Vec<String> = tasks
        .iter()
        .zip(&tallies)
        .filter_map(|(task, t)| {
            t.gave_up_at_demo.map(|slot| {
                format!(
                    "{} (demo {slot}; its finished demos are kept in {})",
                    task.id(),
                    part_dir(&a.out, task).display()
                )
            })
        })
        .collect();
    if !given_up.is_empty() {
        bail!(
            "no successful expert rollout in {} attempts, so these tasks were given up (every other task is merged): {}. \
             Rerun with a larger --max-attempts to continue them, or delete a task's part directory to record it anew with other settings (e.g. a lower --dart)",
            a.max_attempts,
            given_up.join("; ")
        );
    }
    Ok(())
}
