//! One graft attempt in a worker process (paper §IV Step 2): open (or reuse) the grafted scene of a
//! (head task, tail task) pair, start it from the head demo, replay the head segment, judge the
//! rollout under both disturbance rules, and turn it into an augmented demo when the configured
//! rule keeps it.
use super::plan::Segment;
use crate::cmd::datagen::dart_replay::{executed_actions, Rederived, RolloutSeed};
use crate::eval::rollout::object_box;
use anyhow::{Context, Result};
use data::analysis::phases::ApproachRule;
use data::apa::{earliest, first_deviation, first_disturbance, judge, DisturbanceRule, Verdict};
use data::format::{AttrValue, DatasetHeader, DatasetReader, Demo, Image, ImageConvention};
use serde::{Deserialize, Serialize};
use sim::graft::{replay, start_graft, GraftSource};
use sim::{Env, EnvOptions, RemoteEnv, SceneLayout, TaskInfo};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// What was learned about a head task's own scene (once per run).
#[derive(Debug, Clone)]
pub struct HeadScene {
    pub info: TaskInfo,
    pub layout: SceneLayout,
}

/// The grafted scene of one (head task, tail task) pair.
#[derive(Debug, Clone)]
pub struct Pair {
    pub head_task: &'static data::tasks::Task,
    pub bddl_path: PathBuf,
    pub tail_instance: String,
}

/// The outcome of one attempt, as stored and reported.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Record {
    pub tail_task: String,
    pub candidate: usize,
    pub head_task: String,
    pub head_file: PathBuf,
    pub head_demo: String,
    pub segment_len: usize,
    pub seed: u64,
    /// First observation at which the grafted object had moved more than `disturbance_m`.
    pub touched_at: Option<usize>,
    /// First observation at which the end effector had left the source path by `path_deviation_m`.
    pub deflected_at: Option<usize>,
    /// The earlier of the two: where the rollout stops being a clean approach.
    pub disturbed_at: Option<usize>,
    pub max_displacement_m: f64,
    pub max_path_deviation_m: f64,
    /// Sampled resets of the grafted scene it took to place the tail object upright.
    pub placement_tries: u64,
    pub verdict_drop_rule: Verdict,
    pub verdict_cut_rule: Verdict,
    /// The verdict of the configured rule (what was written).
    pub verdict: Verdict,
    pub tail_start: [f64; 3],
    pub head_start: [f64; 3],
    pub seconds: f64,
}

impl Record {
    pub fn kept(&self) -> bool {
        matches!(self.verdict, Verdict::Keep { .. })
    }
}

/// A kept graft: its demo and the header of its file.
pub struct Kept {
    pub header: DatasetHeader,
    pub demo: Demo,
}

/// A worker: one `vla sim-worker` process, reopened per pair.
pub struct Worker {
    pub exe: PathBuf,
    pub id: usize,
    pub image_size: usize,
    pub fast_render: bool,
    env: Option<(PathBuf, RemoteEnv, SceneLayout)>,
    readers: HashMap<PathBuf, DatasetReader>,
    /// A second simulator process with a head task's own scene, for re-deriving DART demos'
    /// executed actions (`datagen::dart_replay`), and what it re-derived, per (file, demo).
    head_env: Option<(String, RemoteEnv)>,
    /// `Err`: the demo did not re-derive, so it is not replayed.
    executed: HashMap<(PathBuf, usize), Rederived>,
}

/// Settle steps of a grafted scene's sampled reset (LIBERO's evaluation uses 10).
const SETTLE: usize = 10;

impl Worker {
    pub fn new(exe: PathBuf, id: usize, image_size: usize, fast_render: bool) -> Self {
        Self {
            exe,
            id,
            image_size,
            fast_render,
            env: None,
            readers: HashMap::new(),
            head_env: None,
            executed: HashMap::new(),
        }
    }

    fn opts(&self, bddl: Option<&Path>, wrist: bool) -> EnvOptions {
        EnvOptions {
            image_size: self.image_size,
            wrist,
            fast_render: self.fast_render,
            // `start_graft` settles the grafted scene itself (it checks the placement first).
            settle_steps: 0,
            bddl_override: bddl.map(|p| p.display().to_string()),
        }
    }

    /// Opens `suite/task` (optionally an edited scene) in this worker's process.
    pub fn open(
        &mut self,
        task: &data::tasks::Task,
        bddl: Option<&Path>,
        wrist: bool,
    ) -> Result<(&mut RemoteEnv, &SceneLayout)> {
        let key = bddl.map(Path::to_path_buf).unwrap_or_else(|| PathBuf::from(task.id()));
        let reuse = self.env.as_ref().is_some_and(|(k, e, _)| *k == key && e.info().wrist == wrist);
        if !reuse {
            let opts = self.opts(bddl, wrist);
            let mut env = match self.env.take() {
                Some((_, mut e, _)) => {
                    e.reopen(task.suite.as_str(), task.name, &opts)
                        .with_context(|| format!("opening {} in worker {}", key.display(), self.id))?;
                    e
                }
                None => RemoteEnv::spawn(&self.exe, &["sim-worker"], self.id, task.suite.as_str(), task.name, &opts)
                    .with_context(|| format!("opening {} in worker {}", key.display(), self.id))?,
            };
            let layout = env.scene_layout()?;
            self.env = Some((key, env, layout));
        }
        let (_, env, layout) = self.env.as_mut().context("worker environment missing")?;
        Ok((env, layout))
    }

    /// The BDDL text of a task, read by the worker's interpreter (opens a scene if none is open).
    pub fn task_bddl(&mut self, task: &data::tasks::Task) -> Result<String> {
        if self.env.is_none() {
            self.open(task, None, false)?;
        }
        let (_, env, _) = self.env.as_mut().context("worker environment missing")?;
        Ok(env.task_bddl(task.suite.as_str(), task.name)?)
    }

    /// The actions that reproduce the head segment's recorded path: the stored ones, or for a
    /// DART demo the executed ones, re-derived once per demo in the head task's own scene
    /// (`Err` with where it parted when the demo does not re-derive).
    fn replay_actions(
        &mut self,
        head_task: &'static data::tasks::Task,
        seg: &Segment,
        labels: &[[f32; 7]],
    ) -> Result<Rederived> {
        let extra = self.reader(&seg.file)?.demo_extra(seg.demo).with_context(|| seg.file.display().to_string())?;
        let Some(rs) = RolloutSeed::of(&extra) else { return Ok(Ok(labels.to_vec())) };
        let key = (seg.file.clone(), seg.demo);
        match self.executed.get(&key) {
            Some(Ok(done)) if done.len() >= labels.len() => return Ok(Ok(done[..labels.len()].to_vec())),
            Some(Err(m)) if m.step < labels.len() => return Ok(Err(*m)),
            _ => {}
        }
        let opts = EnvOptions {
            image_size: self.image_size,
            wrist: seg.wrist,
            fast_render: self.fast_render,
            ..EnvOptions::default() // 10 settle steps, as `vla datagen` opens a task
        };
        let id = head_task.id();
        if self.head_env.as_ref().is_none_or(|(k, _)| *k != id) {
            let env = match self.head_env.take() {
                Some((_, mut e)) => {
                    e.reopen(head_task.suite.as_str(), head_task.name, &opts)
                        .with_context(|| format!("opening {id} in worker {} (DART replay)", self.id))?;
                    e
                }
                None => RemoteEnv::spawn(
                    &self.exe,
                    &["sim-worker"],
                    self.id,
                    head_task.suite.as_str(),
                    head_task.name,
                    &opts,
                )
                .with_context(|| format!("opening {id} in worker {} (DART replay)", self.id))?,
            };
            self.head_env = Some((id, env));
        }
        let (_, env) = self.head_env.as_mut().context("DART replay environment missing")?;
        let what = format!("{} {}", seg.file.display(), seg.demo_name);
        let t0 = Instant::now();
        let got = executed_actions(env, head_task, rs, labels, &what)?;
        match &got {
            Ok(ex) => {
                tracing::debug!(
                    "{what}: {} executed actions re-derived in {:.1} s",
                    ex.len(),
                    t0.elapsed().as_secs_f64()
                )
            }
            Err(m) => tracing::warn!(
                "{what}: its DART rollout does not re-derive (step {}, label differs by {:.1e}); not replayed",
                m.step,
                m.diff
            ),
        }
        self.executed.insert(key, got.clone());
        Ok(got)
    }

    fn reader(&mut self, path: &Path) -> Result<&DatasetReader> {
        if !self.readers.contains_key(path) {
            let r = DatasetReader::open(path).with_context(|| format!("opening {}", path.display()))?;
            self.readers.insert(path.to_path_buf(), r);
        }
        self.readers.get(path).context("reader cache")
    }

    /// One graft attempt. Errors end the run (nothing is recorded, so a rerun retries the attempt).
    #[allow(clippy::too_many_arguments)]
    pub fn graft(
        &mut self,
        pair: &Pair,
        head: &HeadScene,
        seg: &Segment,
        tail: &super::plan::TailTask,
        candidate: usize,
        seed: u64,
        rule: DisturbanceRule,
        s: &super::plan::Settings,
    ) -> Result<(Record, Option<Kept>)> {
        let t0 = Instant::now();
        let (init_state, model_xml, actions, src_ee) = {
            let r = self.reader(&seg.file)?;
            let ctx = || format!("{} {}", seg.file.display(), seg.demo_name);
            let actions = r.actions(seg.demo).with_context(ctx)?;
            let p = r.proprio(seg.demo).with_context(ctx)?;
            let src_ee: Vec<[f64; 3]> =
                p.ee_states.iter().take(seg.end + 1).map(|e| [e[0], e[1], e[2]].map(f64::from)).collect();
            (
                r.init_state(seg.demo).with_context(ctx)?,
                r.model_file(seg.demo).with_context(ctx)?,
                actions[..seg.end].to_vec(),
                src_ee,
            )
        };
        let mut rec = Record {
            tail_task: tail.task.id(),
            candidate,
            head_task: seg.head_task.clone(),
            head_file: seg.file.clone(),
            head_demo: seg.demo_name.clone(),
            segment_len: seg.end,
            seed,
            touched_at: None,
            deflected_at: None,
            disturbed_at: None,
            max_displacement_m: 0.0,
            max_path_deviation_m: 0.0,
            placement_tries: 0,
            verdict_drop_rule: Verdict::Drop(data::apa::DropReason::NotNear { len: 0 }),
            verdict_cut_rule: Verdict::Drop(data::apa::DropReason::NotNear { len: 0 }),
            verdict: Verdict::Drop(data::apa::DropReason::NotNear { len: 0 }),
            tail_start: [0.0; 3],
            head_start: [0.0; 3],
            seconds: 0.0,
        };
        // The labels stay the demo's actions; the replay executes what reproduces the source path.
        let executed = match self.replay_actions(pair.head_task, seg, &actions)? {
            Ok(ex) => ex,
            Err(m) => {
                let v = Verdict::Drop(data::apa::DropReason::NotReplayable { step: m.step });
                (rec.verdict_drop_rule, rec.verdict_cut_rule, rec.verdict) = (v, v, v);
                rec.seconds = t0.elapsed().as_secs_f64();
                return Ok((rec, None));
            }
        };
        let kept = {
            let (env, layout) = self.open(pair.head_task, Some(&pair.bddl_path), seg.wrist)?;
            let layout = layout.clone();
            let src = GraftSource {
                head_layout: &head.layout,
                head_object: pair.head_task.primary_object,
                init_state: &init_state,
                model_xml: &model_xml,
            };
            let start = start_graft(env, &layout, &src, &pair.tail_instance, seed, SETTLE)?;
            rec.tail_start = start.tail_pose.pos;
            rec.head_start = start.head_pose.pos;
            rec.placement_tries = start.placement_tries;
            // The tail object's box, measured where it was placed, before the replay moves it.
            let bx = object_box(env.object_extent(&pair.tail_instance)?);
            let r = replay(env, start.obs.clone(), &executed, &pair.tail_instance)?;
            let ee = r.ee_pos();
            let dist = |a: [f64; 3], b: [f64; 3]| {
                ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
            };
            rec.touched_at = first_disturbance(&r.object_pos, s.disturbance_m);
            rec.deflected_at =
                if s.path_deviation_m > 0.0 { first_deviation(&ee, &src_ee, s.path_deviation_m) } else { None };
            rec.disturbed_at = earliest(rec.touched_at, rec.deflected_at);
            rec.max_displacement_m = r.object_pos.iter().map(|&p| dist(p, r.object_pos[0])).fold(0.0, f64::max);
            rec.max_path_deviation_m = ee.iter().zip(&src_ee).map(|(&a, &b)| dist(a, b)).fold(0.0, f64::max);
            let near = |e: [f64; 3], o: [f64; 3]| ApproachRule::default().near(e, o, &bx);
            rec.verdict_drop_rule = judge(&ee, &r.object_pos, rec.disturbed_at, DisturbanceRule::Drop, near);
            rec.verdict_cut_rule = judge(&ee, &r.object_pos, rec.disturbed_at, DisturbanceRule::Cut, near);
            rec.verdict = if rule == DisturbanceRule::Drop { rec.verdict_drop_rule } else { rec.verdict_cut_rule };
            match rec.verdict.kept_len() {
                None => None,
                Some(len) => {
                    let info = env.info().clone();
                    let model_file = env.model_xml()?;
                    let demo = demo_of(&r, &actions, len, start.state.clone(), model_file, &rec, &pair.tail_instance)?;
                    Some(Kept { header: header_of(&info, &tail.instruction), demo })
                }
            }
        };
        rec.seconds = t0.elapsed().as_secs_f64();
        Ok((rec, kept))
    }
}

fn header_of(info: &TaskInfo, instruction: &str) -> DatasetHeader {
    DatasetHeader {
        env_name: info.problem_name.clone(),
        problem_info: DatasetHeader::libero_problem_info(&info.problem_name, instruction),
        bddl_file_name: info.bddl_file.clone(),
        bddl_file_content: info.bddl_content.clone(),
        env_args: serde_json::from_str(&info.env_args_json).unwrap_or(serde_json::Value::Null),
        image_convention: ImageConvention::OpenCv,
    }
}

fn image(size: usize, data: &[u8]) -> Result<Image> {
    Image::new(size, size, data.to_vec()).map_err(|e| anyhow::anyhow!(e))
}

/// The first `len` steps of a replay as a LIBERO-layout demo with the APA attributes.
fn demo_of(
    r: &sim::graft::Replay,
    actions: &[[f32; 7]],
    len: usize,
    init_state: Vec<f64>,
    model_file: String,
    rec: &Record,
    tail_instance: &str,
) -> Result<Demo> {
    let mut d = Demo { init_state, model_file, ..Default::default() };
    let mut wrist = Vec::new();
    for ((o, a), s) in r.obs.iter().zip(actions).zip(&r.states).take(len) {
        d.actions.push(a.map(f64::from));
        d.states.push(s.clone());
        d.robot_states.push(o.robot_state());
        d.gripper_states.push(o.gripper_qpos);
        d.joint_states.push(o.joint_pos);
        d.ee_states.push(o.ee_state());
        d.agentview.push(image(o.image_size, &o.agentview)?);
        if let Some(w) = &o.wrist {
            wrist.push(image(o.image_size, w)?);
        }
        d.rewards.push(0);
        d.dones.push(0);
    }
    if let Some(last) = d.dones.last_mut() {
        *last = 1;
    }
    if !wrist.is_empty() {
        d.eye_in_hand = Some(wrist);
    }
    let text = |s: &str| AttrValue::Text(s.to_string());
    d.extra.insert("apa_tail_task".into(), text(&rec.tail_task));
    d.extra.insert("apa_tail_object".into(), text(tail_instance));
    d.extra.insert("apa_head_task".into(), text(&rec.head_task));
    d.extra.insert("apa_head_file".into(), text(&rec.head_file.display().to_string()));
    d.extra.insert("apa_head_demo".into(), text(&rec.head_demo));
    d.extra.insert("apa_segment_len".into(), AttrValue::Int(rec.segment_len as i64));
    d.extra.insert("apa_cut".into(), AttrValue::Bool(len < rec.segment_len));
    d.extra.insert("apa_disturbed_at".into(), AttrValue::Int(rec.disturbed_at.map_or(-1, |v| v as i64)));
    d.extra.insert("apa_placement_tries".into(), AttrValue::Int(rec.placement_tries as i64));
    d.extra.insert("apa_candidate".into(), AttrValue::Int(rec.candidate as i64));
    d.extra.insert("source_seed".into(), AttrValue::Int(rec.seed as i64));
    Ok(d)
}
