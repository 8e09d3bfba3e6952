//! One expert rollout of `vla datagen`: a sampled reset (refused when it replays an official
//! init state), the seeded perturbation of the arm joints and the settling, then the scripted
//! expert until it finishes (with DART noise on what is executed), judged by the environment's
//! success predicate after 10 settle steps. The kept rollout is a [`Demo`] with its attributes.
//!
//! The rollout is a pure function of its seed, drawing from one generator in a fixed order (the
//! 7 joint perturbations, then the DART noise of every step); `dart_replay.rs` repeats that
//! order to re-derive the executed actions, so the draws here must not be reordered.
use super::Args;
use anyhow::{Context, Result};
use data::format::{AttrValue, DatasetHeader, Demo, Image, ImageConvention};
use data::tasks::Task;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sim::{Env, Frames, Reset};

use crate::layouts::{distance_to_official, object_xy};

const NOOP: [f32; 7] = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0];

/// The dataset header of the task `env` runs (what the merged file records).
pub(super) fn header_for(env: &dyn Env) -> DatasetHeader {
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
pub(super) enum Attempt {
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
pub fn perturb_and_settle(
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

/// One rollout of `task` from layout seed `seed` (`official`: the task's official layouts).
pub(super) fn rollout(
    env: &mut dyn Env,
    official: &[Vec<[f64; 2]>],
    task: &Task,
    seed: u64,
    a: &Args,
) -> Result<Attempt> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    // Frames nobody stores are not drawn (`Frames::Skip` leaves the simulation and every later
    // frame as they were): the reset, the perturbed state, 4 of the 5 no-op steps, the final hold.
    env.reset_with(&Reset::sampled(seed, a.layout_margin), Frames::Skip)?;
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
        record_frame(&mut d, &mut wrist, env, &obs, a.no_wrist)?;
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
        log_failure(env, task, seed, d.actions.len(), expert.finished());
        return Ok(Attempt::Failed);
    }
    finish_demo(&mut d, wrist, task, seed, nearest, a);
    Ok(Attempt::Kept(Box::new(d)))
}

/// The observation a step starts from: the state, the agentview (and, unless `no_wrist`, the
/// wrist) frame and the proprioception.
fn record_frame(
    d: &mut Demo,
    wrist: &mut Vec<Image>,
    env: &mut dyn Env,
    obs: &sim::Observation,
    no_wrist: bool,
) -> Result<()> {
    d.states.push(env.get_state()?);
    d.agentview.push(image_of(obs)?);
    if !no_wrist {
        let w =
            obs.wrist.as_ref().context("the simulator sent no wrist frame although the wrist camera was asked for")?;
        wrist.push(Image::new(obs.image_size, obs.image_size, w.clone()).map_err(|e| anyhow::anyhow!(e))?);
    }
    d.robot_states.push(obs.robot_state());
    d.gripper_states.push(obs.gripper_qpos);
    d.joint_states.push(obs.joint_pos);
    d.ee_states.push(obs.ee_state());
    Ok(())
}

/// Warns about a failed rollout with the final poses of the objects of interest.
fn log_failure(env: &mut dyn Env, task: &Task, seed: u64, steps: usize, finished: bool) {
    let names = env.info().obj_of_interest.clone();
    let objects: Vec<String> =
        names.iter().filter_map(|o| env.object_pose(o).ok().map(|p| format!("{o} {:.3?}", p.pos))).collect();
    tracing::warn!(
        "{}: rollout (seed {seed}) failed after {steps} steps (expert finished: {finished}); final {}",
        task.id(),
        objects.join(", ")
    );
}

/// Marks the kept demo's last step done and records its wrist frames and attributes (the seed
/// and noise settings `dart_replay` re-derives it from).
fn finish_demo(d: &mut Demo, wrist: Vec<Image>, task: &Task, seed: u64, nearest: f64, a: &Args) {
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
    if a.layout_margin > 0.0 {
        d.extra.insert(super::LAYOUT_MARGIN_ATTR.into(), AttrValue::Float(a.layout_margin));
    }
}
