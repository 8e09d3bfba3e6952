//! The scenes of `vla augment`, before any graft: one pool pass in the head tasks' own scenes
//! ([`prepare`]) learns each head scene (its BDDL and joint layout), reads every tail task's BDDL
//! and re-derives the executed actions of the DART head demos ([`super::executed`]); then
//! [`write_grafts`] writes the grafted BDDL of every (head task, tail task) pair and names the
//! scene its attempts run in ([`graft_scene`]).
use super::executed;
use super::job::{HeadScene, Pair, Sources};
use super::plan::{Plan, Segment, Settings};
use crate::cmd::datagen::dart_replay::RolloutSeed;
use anyhow::{Context, Result};
use data::tasks::Task;
use indicatif::{ProgressBar, ProgressStyle};
use sim::{Env, EnvOptions, Finished, Pool, Processes, Scene};
use std::collections::HashMap;
use std::path::Path;

/// A head task's own scene, as `vla datagen` opens it (its BDDL, 10 settle steps): where the
/// DART demos' executed actions re-derive.
pub fn head_scene(task: &Task, wrist: bool, s: &Settings) -> Scene {
    let opts = EnvOptions {
        image_size: s.image_size,
        wrist,
        fast_render: s.fast_render,
        lean_render: s.lean_render,
        sim_loop: s.sim_loop,
        ..EnvOptions::default()
    };
    Scene::new(task.suite.as_str(), task.name, opts)
}

/// The grafted scene of `pair` with the head segment's wrist setting. `start_graft` settles it
/// itself (it checks the placement first), so the scene opens with no settle steps.
pub fn graft_scene(pair: &Pair, wrist: bool, s: &Settings) -> Scene {
    let opts = EnvOptions {
        image_size: s.image_size,
        wrist,
        fast_render: s.fast_render,
        lean_render: s.lean_render,
        settle_steps: 0,
        bddl_override: Some(pair.bddl_path.display().to_string()),
        sim_loop: s.sim_loop,
        ..EnvOptions::default()
    };
    Scene::new(pair.head_task.suite.as_str(), pair.head_task.name, opts)
}

/// What the preparation pass learned.
pub struct Prepared {
    /// By head task id (head tasks with a pool segment only).
    pub heads: HashMap<String, HeadScene>,
    /// Per tail task of the plan, its BDDL text.
    pub tail_bddls: Vec<String>,
}

/// A job of the preparation pass.
enum Prep<'a> {
    Head(&'static Task),
    TailBddl(&'static Task),
    /// A DART segment whose executed actions are not stored yet.
    Executed(&'static Task, &'a Segment, RolloutSeed),
}

enum Done {
    Head(&'static Task, Box<HeadScene>),
    TailBddl(String),
    Executed,
}

/// The jobs of the pass, each with its head scene: the head scenes first, then the tail BDDLs (in
/// the first head's scene) and the segments to re-derive.
fn jobs<'a>(plan: &'a Plan, sources: &Sources, out: &Path, s: &Settings) -> Result<Vec<(Scene, Prep<'a>)>> {
    let mut jobs = Vec::new();
    for &h in &plan.heads {
        if let Some(seg) = plan.pool.iter().find(|seg| seg.head_task == h.id()) {
            jobs.push((head_scene(h, seg.wrist, s), Prep::Head(h)));
        }
    }
    let first = jobs.first().map(|(scene, _)| scene.clone()).context("no head task has a pool segment")?;
    jobs.extend(plan.tails.iter().map(|t| (first.clone(), Prep::TailBddl(t.task))));
    for seg in &plan.pool {
        let h = plan.heads.iter().find(|h| h.id() == seg.head_task).context("pool segment of no head task")?;
        let Some(rs) = executed::needed(sources.get(&seg.file)?, seg)? else { continue };
        if executed::load(out, h, seg, rs)?.is_none() {
            jobs.push((head_scene(h, seg.wrist, s), Prep::Executed(h, seg, rs)));
        }
    }
    Ok(jobs)
}

type Seat<'a> = sim::Seat<'a, Processes, ()>;

fn run_job(seat: &mut Seat<'_>, job: Prep<'_>, sources: &Sources, out: &Path) -> Result<Done> {
    let (id, scene) = (seat.worker_id(), seat.scene().id());
    let env = seat.env().with_context(|| format!("opening {scene} in worker {id}"))?;
    Ok(match job {
        Prep::Head(h) => Done::Head(h, Box::new(HeadScene { info: env.info().clone(), layout: env.scene_layout()? })),
        Prep::TailBddl(t) => Done::TailBddl(env.task_bddl(t.suite.as_str(), t.name)?),
        Prep::Executed(task, seg, rs) => {
            executed::derive(env, task, sources.get(&seg.file)?, seg, rs, out)?;
            Done::Executed
        }
    })
}

/// Runs the preparation pass in `pool` (see the module docs).
pub fn prepare(pool: &Pool<Processes>, plan: &Plan, sources: &Sources, out: &Path, s: &Settings) -> Result<Prepared> {
    let jobs = jobs(plan, sources, out, s)?;
    let dart = jobs.iter().filter(|(_, j)| matches!(j, Prep::Executed(..))).count();
    tracing::info!("{} head scenes, {dart} DART head segments to re-derive the executed actions of", plan.heads.len());
    let bar = ProgressBar::new(jobs.len() as u64);
    bar.set_style(ProgressStyle::with_template("{bar:40} {pos}/{len} scenes and DART replays {elapsed_precise}")?);
    let done = pool.run(
        jobs,
        |seat: &mut Seat<'_>, job: Prep<'_>| run_job(seat, job, sources, out),
        |_: Finished<'_, Done>| -> Result<()> {
            bar.inc(1);
            Ok(())
        },
    );
    bar.finish();
    let mut p = Prepared { heads: HashMap::new(), tail_bddls: Vec::new() };
    for d in done? {
        match d {
            Done::Head(task, h) => {
                p.heads.insert(task.id(), *h);
            }
            Done::TailBddl(b) => p.tail_bddls.push(b), // in job order: the plan's tail order
            Done::Executed => {}
        }
    }
    Ok(p)
}

/// Writes the grafted BDDL of every (head task, tail task) pair to `<out>/bddl/` and returns the
/// pairs by (head task id, tail index).
pub fn write_grafts(plan: &Plan, p: &Prepared, out: &Path) -> Result<HashMap<(String, usize), Pair>> {
    let bddl_dir = out.join("bddl");
    std::fs::create_dir_all(&bddl_dir).with_context(|| format!("creating {}", bddl_dir.display()))?;
    let mut pairs = HashMap::new();
    for ((k, tail), tail_bddl) in plan.tails.iter().enumerate().zip(&p.tail_bddls) {
        let yaw = sim::graft::init_region_yaw(tail_bddl, tail.task.primary_object)
            .with_context(|| format!("BDDL of {}", tail.task.id()))?;
        for h in &plan.heads {
            let Some(scene) = p.heads.get(&h.id()) else { continue };
            let g = sim::graft::graft_bddl(
                &scene.info.bddl_content,
                h.primary_object,
                &tail.category,
                yaw,
                &tail.instruction,
            )
            .with_context(|| format!("grafting {} into {}", tail.task.primary_object, h.id()))?;
            let path = bddl_dir.join(format!("{}+{}.bddl", h.name, tail.task.name));
            crate::rundir::write_atomic(&path, g.text.as_bytes())?;
            let path = std::fs::canonicalize(&path).unwrap_or(path);
            tracing::info!(
                "{}: {} as {} (yaw range {:?}, applied {})",
                path.display(),
                tail.category,
                g.tail_instance,
                yaw,
                g.yaw_applied
            );
            pairs.insert((h.id(), k), Pair { head_task: h, bddl_path: path, tail_instance: g.tail_instance });
        }
    }
    Ok(pairs)
}
