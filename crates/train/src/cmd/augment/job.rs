//! One graft attempt (paper §IV Step 2), in a worker whose grafted scene of a (head task, tail
//! task) pair is open: start it from the head demo, replay the head segment, judge the rollout
//! under both disturbance rules, and turn it into an augmented demo when the configured rule keeps
//! it. The rounds ([`super::rounds`]) give it a worker and write what it returns.
use super::executed;
use super::plan::{Segment, Settings, TailTask};
use crate::cmd::datagen::dart_replay::Rederived;
use crate::eval::rollout::object_box;
use anyhow::{Context, Result};
use data::analysis::phases::ApproachRule;
use data::apa::{earliest, first_deviation, first_disturbance, judge, DisturbanceRule, DropReason, Verdict};
use data::format::{AttrValue, DatasetHeader, DatasetReader, Demo, Image, ImageConvention};
use serde::{Deserialize, Serialize};
use sim::graft::{replay, start_graft, GraftSource, GraftStart, Replay};
use sim::{Env, SceneLayout, TaskInfo};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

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

/// The head demo files of the pool, opened once and shared by every job (the reader is
/// `Send + Sync`).
#[derive(Default)]
pub struct Sources(HashMap<PathBuf, DatasetReader>);

impl Sources {
    pub fn open<'a>(segments: impl IntoIterator<Item = &'a Segment>) -> Result<Self> {
        let mut files = HashMap::new();
        for seg in segments {
            if !files.contains_key(&seg.file) {
                let r = DatasetReader::open(&seg.file).with_context(|| format!("opening {}", seg.file.display()))?;
                files.insert(seg.file.clone(), r);
            }
        }
        Ok(Self(files))
    }

    pub fn get(&self, file: &Path) -> Result<&DatasetReader> {
        self.0.get(file).with_context(|| format!("{} is not a head demo file of the pool", file.display()))
    }
}

/// What an attempt takes from its head demo: the segment's start, its labels, the actions that
/// reproduce its recorded path, and that path.
pub struct Source {
    pub init_state: Vec<f64>,
    pub model_xml: String,
    /// The demo's actions over the segment: the labels the augmented demo records.
    pub labels: Vec<[f32; 7]>,
    /// What the replay executes: the labels, or a DART demo's executed actions ([`executed`]);
    /// `Err` for a DART demo whose executed actions did not re-derive (it is not replayed).
    pub replay: Rederived,
    /// The end effector's recorded positions, observations 0..=end.
    pub ee: Vec<[f64; 3]>,
}

impl Source {
    /// Reads segment `seg` of its file; a DART demo's executed actions come from the output
    /// directory `out`, where the preparation pass left them.
    pub fn read(r: &DatasetReader, seg: &Segment, task: &data::tasks::Task, out: &Path) -> Result<Self> {
        let ctx = || format!("{} {}", seg.file.display(), seg.demo_name);
        let mut labels = r.actions(seg.demo).with_context(ctx)?;
        labels.truncate(seg.end);
        let p = r.proprio(seg.demo).with_context(ctx)?;
        let ee = p.ee_states.iter().take(seg.end + 1).map(|e| [e[0], e[1], e[2]].map(f64::from)).collect();
        let replay = match executed::needed(r, seg)? {
            None => Ok(labels.clone()),
            Some(rs) => executed::load(out, task, seg, rs)?.with_context(|| {
                format!(
                    "{}: the executed actions of this DART demo are missing from {} (the preparation pass writes them)",
                    ctx(),
                    executed::path(out, task, seg).display()
                )
            })?,
        };
        Ok(Self {
            init_state: r.init_state(seg.demo).with_context(ctx)?,
            model_xml: r.model_file(seg.demo).with_context(ctx)?,
            labels,
            replay,
            ee,
        })
    }
}

/// One graft attempt: tail task `tail` tries candidate `candidate` (segment `seg`) in `pair`'s
/// grafted scene.
pub struct Attempt<'a> {
    pub pair: &'a Pair,
    pub head: &'a HeadScene,
    pub seg: &'a Segment,
    pub tail: &'a TailTask,
    pub candidate: usize,
    /// Of the grafted scene's sampled reset (`plan::graft_seed`).
    pub seed: u64,
    pub settings: &'a Settings,
    pub source: &'a Source,
}

/// Settle steps of a grafted scene's sampled reset (LIBERO's evaluation uses 10).
const SETTLE: usize = 10;

/// Runs attempt `a` in `env`, the pair's grafted scene (`layout` its [`Env::scene_layout`]); the
/// caller times it (`Record::seconds`). Errors end the run (nothing is recorded, so a rerun retries the attempt).
pub fn graft(env: &mut dyn Env, layout: &SceneLayout, a: &Attempt<'_>) -> Result<(Record, Option<Kept>)> {
    let (pair, src) = (a.pair, a.source);
    let mut rec = blank_record(a);
    let actions = match &src.replay {
        Ok(actions) => actions,
        Err(m) => {
            let v = Verdict::Drop(DropReason::NotReplayable { step: m.step });
            (rec.verdict_drop_rule, rec.verdict_cut_rule, rec.verdict) = (v, v, v);
            return Ok((rec, None));
        }
    };
    let source = GraftSource {
        head_layout: &a.head.layout,
        head_object: pair.head_task.primary_object,
        init_state: &src.init_state,
        model_xml: &src.model_xml,
    };
    let start = start_graft(env, layout, &source, &pair.tail_instance, a.seed, SETTLE)?;
    rec.tail_start = start.tail_pose.pos;
    rec.head_start = start.head_pose.pos;
    rec.placement_tries = start.placement_tries;
    // The tail object's box, measured where it was placed, before the replay moves it.
    let bx = object_box(env.object_extent(&pair.tail_instance)?);
    let r = replay(env, start.obs.clone(), actions, &pair.tail_instance)?;
    let near = |e: [f64; 3], o: [f64; 3]| ApproachRule::default().near(e, o, &bx);
    judge_replay(&mut rec, &r, &src.ee, a.settings, near);
    let kept = match rec.verdict.kept_len() {
        None => None,
        Some(len) => Some(keep(env, &r, &start, len, &rec, a)?),
    };
    Ok((rec, kept))
}

/// The record of attempt `a` before anything ran.
fn blank_record(a: &Attempt<'_>) -> Record {
    let nothing = Verdict::Drop(DropReason::NotNear { len: 0 });
    Record {
        tail_task: a.tail.task.id(),
        candidate: a.candidate,
        head_task: a.seg.head_task.clone(),
        head_file: a.seg.file.clone(),
        head_demo: a.seg.demo_name.clone(),
        segment_len: a.seg.end,
        seed: a.seed,
        touched_at: None,
        deflected_at: None,
        disturbed_at: None,
        max_displacement_m: 0.0,
        max_path_deviation_m: 0.0,
        placement_tries: 0,
        verdict_drop_rule: nothing,
        verdict_cut_rule: nothing,
        verdict: nothing,
        tail_start: [0.0; 3],
        head_start: [0.0; 3],
        seconds: 0.0,
    }
}

/// The disturbance signals of replay `r` against the source path `src_ee`, and the verdicts of
/// both rules (`near`: the end effector is at the tail object).
fn judge_replay(
    rec: &mut Record,
    r: &Replay,
    src_ee: &[[f64; 3]],
    s: &Settings,
    near: impl Fn([f64; 3], [f64; 3]) -> bool,
) {
    let ee = r.ee_pos();
    let dist =
        |a: [f64; 3], b: [f64; 3]| ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt();
    rec.touched_at = first_disturbance(&r.object_pos, s.disturbance_m);
    rec.deflected_at = if s.path_deviation_m > 0.0 { first_deviation(&ee, src_ee, s.path_deviation_m) } else { None };
    rec.disturbed_at = earliest(rec.touched_at, rec.deflected_at);
    rec.max_displacement_m = r.object_pos.iter().map(|&p| dist(p, r.object_pos[0])).fold(0.0, f64::max);
    rec.max_path_deviation_m = ee.iter().zip(src_ee).map(|(&a, &b)| dist(a, b)).fold(0.0, f64::max);
    rec.verdict_drop_rule = judge(&ee, &r.object_pos, rec.disturbed_at, DisturbanceRule::Drop, &near);
    rec.verdict_cut_rule = judge(&ee, &r.object_pos, rec.disturbed_at, DisturbanceRule::Cut, &near);
    rec.verdict = if s.disturbance == DisturbanceRule::Drop { rec.verdict_drop_rule } else { rec.verdict_cut_rule };
}

/// The kept first `len` steps of replay `r` as an augmented demo with its file's header.
fn keep(env: &mut dyn Env, r: &Replay, start: &GraftStart, len: usize, rec: &Record, a: &Attempt<'_>) -> Result<Kept> {
    let header = header_of(env.info(), &a.tail.instruction);
    let model_file = env.model_xml()?;
    let demo = demo_of(r, &a.source.labels, len, start.state.clone(), model_file, rec, &a.pair.tail_instance)?;
    Ok(Kept { header, demo })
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
