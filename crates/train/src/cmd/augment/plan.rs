//! What `vla augment` will do, decided before any simulation: the head and tail tasks of the
//! configured long-tail set (paper §III-B: head = top 30% of tasks by demo count), the head demos
//! of the training subset, their approach segments (Step 1), the seeded pool, and each tail task's
//! ordered list of candidate segments. Tail tasks need no demo files: they contribute only their
//! primary object and instruction.
use crate::config::{ApaCut, Config};
use anyhow::{bail, Context, Result};
use data::apa::{approach_end, candidate_order, select_head_pool, CutRule};
use data::construct::{select_demos, split_head_tail, AvailableDemos, HEAD_FRACTION};
use data::format::DatasetReader;
use data::instruction::{format_augmented, object_category, parse_instruction};
use data::task_set::{parse_counts, parse_task_set, DemoCount};
use data::tasks::Task;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// One source segment: steps `[0, end)` of a head demo.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Segment {
    pub head_task: String,
    pub file: PathBuf,
    /// Demo position in its file and its group name.
    pub demo: usize,
    pub demo_name: String,
    pub end: usize,
    pub demo_len: usize,
    pub wrist: bool,
}

#[derive(Debug, Clone)]
pub struct TailTask {
    pub task: &'static Task,
    /// LIBERO object category of the primary object (`ketchup_1` → `ketchup`).
    pub category: String,
    /// Step 3: "approach the [target]" with the target parsed from the task's instruction.
    pub instruction: String,
}

#[derive(Debug, Clone)]
pub struct Plan {
    pub heads: Vec<&'static Task>,
    pub tails: Vec<TailTask>,
    pub pool: Vec<Segment>,
    /// `orders[k]`: indices into `pool`, the order tail task k tries them in.
    pub orders: Vec<Vec<usize>>,
    /// Head demos of the pool without an approach phase (Step 1 found no closing), with why.
    pub unsegmented: Vec<String>,
}

/// The settings an output directory was made with; a rerun with other settings is refused
/// (except for the control loop, whose two choices agree within round-off).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Settings {
    pub format: u32,
    pub data_root: PathBuf,
    pub tasks: String,
    pub counts: String,
    pub subset_seed: u64,
    /// `data.val_demos`: held-out demos are never grafted from (absent in older manifests).
    #[serde(default)]
    pub val_demos: usize,
    pub n_aug: usize,
    pub seed: u64,
    pub head_pool: usize,
    pub image_size: usize,
    pub fast_render: bool,
    /// Absent (false) in manifests written before the lean profile existed.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub lean_render: bool,
    pub cut: ApaCut,
    pub qpos_min_drop: f64,
    pub disturbance: data::apa::DisturbanceRule,
    pub disturbance_m: f64,
    pub path_deviation_m: f64,
    pub max_tries: usize,
    /// `--sim-loop`; recorded in the manifest, not part of what a rerun must match.
    #[serde(skip)]
    pub sim_loop: sim::SimLoop,
}

impl PartialEq for Settings {
    /// Equal when their serialized forms are: every setting but the control loop.
    fn eq(&self, other: &Self) -> bool {
        serde_json::to_value(self).ok() == serde_json::to_value(other).ok()
    }
}

impl Settings {
    pub fn of(cfg: &Config) -> Self {
        let a = &cfg.apa;
        Self {
            // 2: DART head demos are replayed by their executed actions (`datagen::dart_replay`).
            format: 2,
            data_root: cfg.data.root.clone(),
            tasks: cfg.data.tasks.clone(),
            counts: cfg.data.counts.clone(),
            subset_seed: cfg.data.subset_seed,
            val_demos: cfg.data.val_demos,
            n_aug: a.n_aug,
            seed: a.seed,
            head_pool: a.head_pool,
            image_size: a.image_size,
            fast_render: a.fast_render,
            lean_render: a.lean_render,
            cut: a.cut,
            qpos_min_drop: a.qpos_min_drop,
            disturbance: a.disturbance,
            disturbance_m: a.disturbance_m,
            path_deviation_m: a.path_deviation_m,
            max_tries: a.max_tries,
            sim_loop: sim::SimLoop::default(),
        }
    }

    pub fn cut_rule(&self) -> CutRule {
        match self.cut {
            ApaCut::GripperAction => CutRule::GripperAction,
            ApaCut::GripperQpos => CutRule::GripperQpos { min_drop: self.qpos_min_drop },
        }
    }
}

fn open(task: &Task, root: &std::path::Path) -> Result<(PathBuf, DatasetReader)> {
    let path = data::training_set::task_file(root, task)?;
    let r = DatasetReader::open(&path).with_context(|| format!("opening {}", path.display()))?;
    // APA replays demos from their simulator states; a file converted from LeRobot has none.
    if r.num_demos() > 0 {
        if let Some(from) = r.sim_state_absent(0).with_context(|| format!("reading {}", path.display()))? {
            bail!(
                "{}: its demos have no simulator states, init states or scene MJCF ({from}; attribute {}), \
                 which APA needs to replay head demos; augment demos recorded in the simulator (`vla datagen`)",
                path.display(),
                data::format::names::SIM_STATE_ABSENT
            );
        }
    }
    Ok((path, r))
}

/// Builds the plan of a config (see the module docs).
pub fn build(cfg: &Config) -> Result<Plan> {
    let s = Settings::of(cfg);
    let tasks = parse_task_set(&cfg.data.tasks).context("data.tasks")?;
    let counts = parse_counts(&cfg.data.counts, &tasks).context("data.counts")?;
    let mut n: Vec<usize> = Vec::with_capacity(tasks.len());
    for (t, c) in tasks.iter().zip(&counts) {
        // Tail tasks need no file of their own (their demos come from the head tasks), so a
        // file is opened only where its count is asked for.
        n.push(match c {
            DemoCount::Exactly(k) => *k,
            DemoCount::All => open(t, &cfg.data.root)?.1.num_demos(),
        });
    }
    let split = split_head_tail(&n, HEAD_FRACTION);
    if split.tail.is_empty() {
        bail!("data.tasks / data.counts: every task is a head task, so there is no tail task to augment");
    }
    let heads: Vec<&'static Task> = split.head.iter().map(|&i| tasks[i]).collect();
    let head_counts: Vec<DemoCount> = split.head.iter().map(|&i| counts[i]).collect();
    let (files, head_demos) = training_head_demos(cfg, &heads, &head_counts)?;
    let pool_idx = select_head_pool(head_demos.len(), cfg.apa.head_pool, cfg.apa.seed)?;
    let (pool, unsegmented) = segment_pool(cfg, &s, &heads, &files, &head_demos, &pool_idx)?;
    let tails = split.tail.iter().map(|&i| tail_task(tasks[i])).collect::<Result<Vec<_>>>()?;
    let orders = candidate_order(pool.len(), tails.len(), cfg.apa.n_aug, cfg.apa.seed)?;
    Ok(Plan { heads, tails, pool, orders, unsegmented })
}

/// A head demo of the training subset: (head index, demo index in its file, demo name).
type HeadDemo = (usize, usize, String);

/// A head task's demo file, open.
type HeadFile = (PathBuf, DatasetReader);

/// The head tasks' files and the head demos of the training subset: the same per-task seeded
/// subset the trainer keeps, without the demos it holds out for validation.
fn training_head_demos(
    cfg: &Config,
    heads: &[&'static Task],
    head_counts: &[DemoCount],
) -> Result<(Vec<HeadFile>, Vec<HeadDemo>)> {
    let mut files = Vec::new();
    let mut available = Vec::new();
    for t in heads {
        let (path, r) = open(t, &cfg.data.root)?;
        available.push(AvailableDemos { task: t.id(), demos: r.demo_names().iter().map(|d| d.to_string()).collect() });
        files.push((path, r));
    }
    // Each task's held-out draw ignores the other tasks.
    let spec = data::holdout::hold_out(
        select_demos(&available, head_counts, cfg.data.subset_seed)?,
        cfg.data.val_demos,
        cfg.data.subset_seed,
    )?;
    let mut head_demos = Vec::new();
    for (hi, sel) in spec.tasks.iter().enumerate() {
        let names = files[hi].1.demo_names().iter().map(|d| d.to_string()).collect::<Vec<_>>();
        for name in &sel.demos {
            let i = names.iter().position(|n| n == name).context("selected demo vanished")?;
            head_demos.push((hi, i, name.clone()));
        }
    }
    Ok((files, head_demos))
}

/// Step 1 on every pool demo: the segments, and why the others have no approach phase. The
/// demos' frames must all have `apa.image_size`.
fn segment_pool(
    cfg: &Config,
    s: &Settings,
    heads: &[&'static Task],
    files: &[HeadFile],
    head_demos: &[HeadDemo],
    pool_idx: &[usize],
) -> Result<(Vec<Segment>, Vec<String>)> {
    let mut pool = Vec::new();
    let mut unsegmented = Vec::new();
    let mut image_size = None;
    for &p in pool_idx {
        let (hi, i, name) = &head_demos[p];
        let (path, r) = &files[*hi];
        let id = format!("{}/{name}", path.display());
        let actions = r.actions(*i).with_context(|| id.clone())?;
        let proprio = r.proprio(*i).with_context(|| id.clone())?;
        let size = r.image_size(*i)?;
        if *image_size.get_or_insert(size) != size {
            bail!("{id}: {size:?} frames, other head demos have {image_size:?}");
        }
        match approach_end(&id, &actions, &proprio.gripper_states, s.cut_rule()) {
            Ok(end) => pool.push(Segment {
                head_task: heads[*hi].id(),
                file: path.clone(),
                demo: *i,
                demo_name: name.clone(),
                end,
                demo_len: actions.len(),
                wrist: r.wrist_size(*i)?.is_some(),
            }),
            Err(e) => unsegmented.push(e.to_string()),
        }
    }
    let image_size = image_size.unwrap_or((0, 0));
    if image_size != (cfg.apa.image_size, cfg.apa.image_size) {
        bail!(
            "apa.image_size = {} but the head demos under {} are {}x{}; grafted frames must match the originals (set apa.image_size = {})",
            cfg.apa.image_size,
            cfg.data.root.display(),
            image_size.0,
            image_size.1,
            image_size.0
        );
    }
    if pool.is_empty() {
        bail!("no head demo has an approach phase ({} tried): {}", pool_idx.len(), unsegmented.join("; "));
    }
    Ok((pool, unsegmented))
}

/// A tail task with its object category and the augmented demos' instruction ("approach the X").
fn tail_task(task: &'static Task) -> Result<TailTask> {
    let target = parse_instruction(task.instruction).with_context(|| format!("tail task {}", task.id()))?.target_object;
    Ok(TailTask {
        task,
        category: object_category(task.primary_object).to_string(),
        instruction: format_augmented(&target),
    })
}

/// Seed of one graft attempt (the grafted scene's sampled reset).
pub fn graft_seed(seed: u64, tail: &Task, candidate: usize) -> u64 {
    let mut h = data::hash::Fnv1a::default();
    h.str("apa");
    h.u64(seed);
    h.str(&tail.id());
    h.u64(candidate as u64);
    h.finish()
}
