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
//! stopped; parts are merged into the task file when all its demos exist. A task file with fewer
//! demos than asked for is grown: its demos are checked to be this --seed's first slots, and only
//! the missing slots are made (`datagen/grow.rs`).
//! The demos run in a [`sim::Pool`] of `vla sim-worker` processes, each worker keeping its task
//! (and the task's official layouts) while it has demos of it.
//! A task whose expert fails `--max-attempts` times in a row on one demo is given up (its
//! remaining demos are not tried, its finished parts are kept); the other tasks still run and are
//! merged, and the command then fails naming the task.
//!
//! [`run`] reads as the command's steps; their parts are in `datagen/`: `jobs.rs` (the demos
//! still to make and the worker pool), `rollout.rs` (one expert rollout), `finish.rs` (merging
//! and the report), and `dart_replay.rs` (re-deriving a DART demo's executed actions).
use anyhow::{bail, Context, Result};
use data::task_set::{parse_counts, parse_task_set, DemoCount};
use data::tasks::Task;
use sim::EnvOptions;
use std::path::{Path, PathBuf};
use std::time::Instant;

pub mod dart_replay;
mod finish;
mod grow;
mod jobs;
mod rollout;

pub use rollout::perturb_and_settle;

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
    /// The lean render profile: fast render with the scene's second light off (implies
    /// --fast-render; recorded in datagen-last-run.json, which evaluations follow).
    #[arg(long)]
    pub lean_render: bool,
    #[command(flatten)]
    pub sim: super::sim_flags::SimLoopArgs,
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
    /// Widen where objects are placed: every movable object's table region grows by this many
    /// metres on each side (LIBERO's own regions are about a centimetre wide, so every layout of
    /// a task puts its objects in nearly the same place). 0 = LIBERO's regions. Recorded per demo
    /// as the `layout_margin_m` attribute; a demo that still lands within `--official-tolerance`
    /// of an official init state is refused as before.
    #[arg(long, default_value_t = 0.0)]
    pub layout_margin: f64,
}

/// The demo attribute that records `--layout-margin` (absent: 0).
pub const LAYOUT_MARGIN_ATTR: &str = "layout_margin_m";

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

pub fn run(a: Args) -> Result<()> {
    let (tasks, counts) = tasks_and_counts(&a)?;
    let _lock = crate::outputs::claim(&a.out, crate::outputs::Kind::Dataset, "--out")?;
    let exe = std::env::current_exe().context("locating the vla executable")?;
    let opts = EnvOptions {
        image_size: a.image_size,
        wrist: !a.no_wrist,
        fast_render: a.fast_render || a.lean_render,
        lean_render: a.lean_render,
        sim_loop: a.sim.sim_loop,
        ..Default::default()
    };
    let plan = jobs::plan(&a, &tasks, &counts)?;
    let total: usize = counts.iter().sum();
    tracing::info!(
        "datagen: {} tasks, {total} demos ({} already done), {} workers",
        tasks.len(),
        plan.done_already,
        a.workers
    );
    let started = Instant::now();
    let (made, tallies) = jobs::make_demos(&a, &tasks, plan, total, exe, &opts)?;
    finish::merge_finished(&a, &tasks, &counts, &tallies)?;
    finish::report(&a, &tallies, made, started.elapsed().as_secs_f64())?;
    finish::refuse_given_up(&a, &tasks, &tallies)
}

/// The tasks and their demo counts, checked before anything is written: every task has a
/// scripted expert, every count is a number, and `--dart` is a standard deviation.
fn tasks_and_counts(a: &Args) -> Result<(Vec<&'static Task>, Vec<usize>)> {
    anyhow::ensure!(a.workers >= 1, "--workers must be at least 1");
    let tasks = parse_task_set(&a.tasks)?;
    data::task_set::ensure_unperturbed(&tasks, &a.tasks)?;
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
    if !(a.layout_margin.is_finite() && (0.0..=sim::MAX_LAYOUT_MARGIN_M).contains(&a.layout_margin)) {
        bail!(
            "--layout-margin {} must be between 0 and {} m (how far each object's region grows on every side)",
            a.layout_margin,
            sim::MAX_LAYOUT_MARGIN_M
        );
    }
    if !(a.dart.is_finite() && (0.0..=1.0).contains(&a.dart)) {
        bail!("--dart {} must be a standard deviation in action units between 0 and 1 (e.g. 0.2)", a.dart);
    }
    Ok((tasks, counts))
}
