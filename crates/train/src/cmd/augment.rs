//! `vla augment --config FILE`: Approaching-Phase Augmentation (paper §IV) of a long-tail set.
//!
//! Step 1 cuts the approach segment out of head-task demos of the training subset ([`plan`]);
//! Step 2 grafts each tail task's primary object into a head scene in the real simulator and
//! replays a segment there, re-rendering every frame ([`job`]); Step 3 gives the augmented demos
//! "approach the [target]" as their file's instruction (the trainer formats the originals). The
//! output, `data.augmented`, holds one LIBERO-layout file per tail task (`<task>_apa.hdf5`, n_aug
//! demos each, every demo tagged `apa_tail_task`), the grafted BDDL files (`bddl/`), a contact
//! sheet (`contact_sheet.png`) and `apa-manifest.json` with the settings and every attempt.
//!
//! Attempts run in rounds ([`rounds`]): every tail task tries as many candidate segments as it
//! still needs, dropped grafts are replaced by the next candidates in the next round, so the
//! result depends on the seed only, not on worker timing. Each attempt is saved as it finishes (a part file for
//! a kept demo, a JSON record for every attempt), so a killed run resumes; a finished directory
//! with the same settings is a cache and a rerun does nothing; other settings are refused.
mod job;
mod plan;
mod rounds;
mod sheet;

use crate::config::Config;
use anyhow::{bail, Context, Result};
use data::apa::{DropReason, Verdict};
use data::format::{merge_parts, PartDir};
use data::json_io::{read_json, write_json_atomic};
use job::{HeadScene, Pair, Record, Worker};
use plan::{Plan, Settings};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Experiment config (TOML) with an [apa] section and data.augmented, e.g. configs/apa.toml.
    #[arg(long)]
    pub config: PathBuf,
    /// Override a config value, e.g. --set apa.n_aug=3 (repeatable).
    #[arg(long = "set", value_name = "SECTION.KEY=VALUE")]
    pub set: Vec<String>,
}

/// Per tail task, as reported.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct TailSummary {
    pub task: String,
    pub file: Option<PathBuf>,
    pub instruction: String,
    pub kept: usize,
    pub tried: usize,
    /// How many attempts each rule would keep.
    pub kept_by_drop_rule: usize,
    pub kept_by_cut_rule: usize,
    /// Attempts whose object moved / whose robot was deflected / either (before the end).
    pub touched: usize,
    pub deflected: usize,
    pub disturbed: usize,
    pub cut: usize,
    pub dropped_not_near: usize,
    pub dropped_disturbed: usize,
    pub dropped_cut_to_nothing: usize,
    /// Head demos whose executed actions did not re-derive (absent in older manifests).
    #[serde(default)]
    pub dropped_not_replayable: usize,
    pub frames: usize,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Manifest {
    pub settings: Settings,
    pub complete: bool,
    pub tails: Vec<TailSummary>,
    pub pool: Vec<plan::Segment>,
    pub unsegmented: Vec<String>,
    pub records: Vec<Record>,
    pub contact_sheet: Option<PathBuf>,
    pub sheet_rows: Vec<sheet::Row>,
}

/// The augmented file of a tail task.
pub fn tail_file(out: &Path, task: &data::tasks::Task) -> PathBuf {
    out.join(format!("{}_apa.hdf5", task.name))
}

fn parts_dir(out: &Path, task: &data::tasks::Task) -> PathBuf {
    out.join(".parts").join(task.name)
}

fn record_path(out: &Path, task: &data::tasks::Task, candidate: usize) -> PathBuf {
    parts_dir(out, task).join(format!("attempt_{candidate:06}.json"))
}

fn load_records(out: &Path, task: &data::tasks::Task) -> Result<BTreeMap<usize, Record>> {
    let dir = parts_dir(out, task);
    let parts = PartDir::create(&dir)?;
    let mut recs = BTreeMap::new();
    for e in std::fs::read_dir(&dir).with_context(|| format!("reading {}", dir.display()))? {
        let p = e?.path();
        let name = p.file_name().and_then(|n| n.to_str()).unwrap_or_default().to_string();
        let Some(c) =
            name.strip_prefix("attempt_").and_then(|n| n.strip_suffix(".json")).and_then(|n| n.parse::<usize>().ok())
        else {
            continue;
        };
        let r: Record = read_json(&p)?;
        // A kept attempt whose demo part is missing is redone.
        if !r.kept() || parts.is_finished(c) {
            recs.insert(c, r);
        }
    }
    Ok(recs)
}

fn summarize(task: &data::tasks::Task, instruction: &str, recs: &[&Record]) -> TailSummary {
    let mut s =
        TailSummary { task: task.id(), instruction: instruction.to_string(), tried: recs.len(), ..Default::default() };
    for r in recs {
        s.kept_by_drop_rule += usize::from(r.verdict_drop_rule.kept_len().is_some());
        s.kept_by_cut_rule += usize::from(r.verdict_cut_rule.kept_len().is_some());
        s.touched += usize::from(r.touched_at.is_some());
        s.deflected += usize::from(r.deflected_at.is_some());
        s.disturbed += usize::from(r.disturbed_at.is_some());
        match r.verdict {
            Verdict::Keep { len, cut } => {
                s.kept += 1;
                s.cut += usize::from(cut);
                s.frames += len;
            }
            Verdict::Drop(DropReason::NotNear { .. }) => s.dropped_not_near += 1,
            Verdict::Drop(DropReason::Disturbed { .. }) => s.dropped_disturbed += 1,
            Verdict::Drop(DropReason::CutToNothing { .. }) => s.dropped_cut_to_nothing += 1,
            Verdict::Drop(DropReason::NotReplayable { .. }) => s.dropped_not_replayable += 1,
        }
    }
    s
}

fn print_report(m: &Manifest) {
    println!(
        "{:<55} {:>4} {:>5} {:>9} {:>8} {:>5} {:>7} {:>4} {:>4} {:>8} {:>7} {:>7}",
        "tail task",
        "kept",
        "tried",
        "drop-rule",
        "cut-rule",
        "moved",
        "deflect",
        "cut",
        "far",
        "cut-to-0",
        "no-path",
        "frames"
    );
    for t in &m.tails {
        println!(
            "{:<55} {:>4} {:>5} {:>9} {:>8} {:>5} {:>7} {:>4} {:>4} {:>8} {:>7} {:>7}",
            t.task.rsplit('/').next().unwrap_or(&t.task),
            t.kept,
            t.tried,
            t.kept_by_drop_rule,
            t.kept_by_cut_rule,
            t.touched,
            t.deflected,
            t.cut,
            t.dropped_not_near,
            t.dropped_cut_to_nothing,
            t.dropped_not_replayable,
            t.frames
        );
    }
    let (kept, tried): (usize, usize) = m.tails.iter().fold((0, 0), |a, t| (a.0 + t.kept, a.1 + t.tried));
    let (kd, kc): (usize, usize) =
        m.tails.iter().fold((0, 0), |a, t| (a.0 + t.kept_by_drop_rule, a.1 + t.kept_by_cut_rule));
    println!("{kept} augmented demos from {tried} grafts; of these grafts the drop rule keeps {kd}, the cut rule {kc} (configured: {:?})", m.settings.disturbance);
    if let Some(s) = &m.contact_sheet {
        println!("contact sheet: {}", s.display());
    }
}

/// Head scenes and the grafted scene of every (head task, tail task) pair, using worker 0.
/// Head scenes by head task id, and grafted scenes by (head task id, tail index).
type Scenes = (HashMap<String, HeadScene>, HashMap<(String, usize), Pair>);

fn prepare_scenes(w: &mut Worker, plan: &Plan, out: &Path) -> Result<Scenes> {
    let mut heads = HashMap::new();
    for h in &plan.heads {
        if !plan.pool.iter().any(|s| s.head_task == h.id()) {
            continue;
        }
        let (env, layout) = w.open(h, None, false)?;
        use sim::Env;
        heads.insert(h.id(), HeadScene { info: env.info().clone(), layout: layout.clone() });
    }
    let bddl_dir = out.join("bddl");
    std::fs::create_dir_all(&bddl_dir).with_context(|| format!("creating {}", bddl_dir.display()))?;
    let mut pairs = HashMap::new();
    for (k, tail) in plan.tails.iter().enumerate() {
        let tail_bddl = w.task_bddl(tail.task)?;
        let yaw = sim::graft::init_region_yaw(&tail_bddl, tail.task.primary_object)
            .with_context(|| format!("BDDL of {}", tail.task.id()))?;
        for h in &plan.heads {
            let Some(scene) = heads.get(&h.id()) else { continue };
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
    Ok((heads, pairs))
}

/// The config as `train` reads it, minus `train.init_from`: generating augmented demos does not
/// need the checkpoint a run fine-tunes from (it may not exist yet).
fn load_config(path: &Path, overrides: &[String]) -> Result<Config> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut doc: toml::Table = toml::from_str(&text).with_context(|| format!("parsing {}", path.display()))?;
    for o in overrides {
        crate::config::apply_override(&mut doc, o)?;
    }
    if let Some(t) = doc.get_mut("train").and_then(|t| t.as_table_mut()) {
        t.remove("init_from");
    }
    let text = toml::to_string(&doc).context("re-serializing the config")?;
    Ok(Config::from_toml_str(&text, path, &[])?)
}

/// What a run works on, resolved from the arguments before any work.
struct Target {
    cfg: Config,
    /// `data.augmented`.
    out: PathBuf,
    settings: Settings,
    manifest_path: PathBuf,
    sheet_path: PathBuf,
    /// The manifest an earlier run left, made under the same settings (others are refused).
    previous: Option<Manifest>,
}

/// Reads the config, creates the output directory and checks an earlier run's manifest.
fn resolve(a: &Args) -> Result<Target> {
    let cfg = load_config(&a.config, &a.set)?;
    let out = cfg
        .data
        .augmented
        .clone()
        .with_context(|| format!("{}: data.augmented is not set, so this config trains without augmentation and there is nothing to generate", a.config.display()))?;
    let settings = Settings::of(&cfg);
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let manifest_path = out.join("apa-manifest.json");
    let sheet_path = out.join("contact_sheet.png");
    let previous: Option<Manifest> = if manifest_path.exists() { Some(read_json(&manifest_path)?) } else { None };
    if let Some(m) = &previous {
        if m.settings != settings {
            bail!(
                "{} holds augmented demos made with other settings ({}); use another data.augmented directory or delete this one\nthere: {:?}\nnow:   {:?}",
                out.display(),
                manifest_path.display(),
                m.settings,
                settings
            );
        }
    }
    Ok(Target { cfg, out, settings, manifest_path, sheet_path, previous })
}

/// A finished directory with every file in place is a cache: redraws a missing contact sheet,
/// reports, and returns true.
fn up_to_date(t: &Target) -> Result<bool> {
    let Some(mut m) = t.previous.clone() else { return Ok(false) };
    if !(m.complete && m.tails.iter().all(|t| t.file.as_ref().is_none_or(|f| f.exists()))) {
        return Ok(false);
    }
    if !t.sheet_path.exists() {
        let files: Vec<PathBuf> = m.tails.iter().filter_map(|t| t.file.clone()).collect();
        m.sheet_rows = sheet::write(&files, &t.sheet_path)?;
        m.contact_sheet = Some(t.sheet_path.clone());
        write_json_atomic(&t.manifest_path, &m)?;
    }
    println!(
        "{} is up to date ({} files); nothing to do",
        t.out.display(),
        m.tails.iter().filter(|t| t.file.is_some()).count()
    );
    print_report(&m);
    Ok(true)
}

/// Writes the manifest of a run in progress (complete = false, the earlier run's records kept
/// until this one ends) and returns it with its records cleared, to be filled at the end.
fn begin_manifest(t: &Target, plan: &Plan) -> Result<Manifest> {
    for u in &plan.unsegmented {
        tracing::warn!("Step 1: {u}");
    }
    let mut manifest = Manifest {
        settings: t.settings.clone(),
        complete: false,
        tails: vec![],
        pool: plan.pool.clone(),
        unsegmented: plan.unsegmented.clone(),
        records: t.previous.as_ref().map(|m| m.records.clone()).unwrap_or_default(),
        contact_sheet: None,
        sheet_rows: vec![],
    };
    write_json_atomic(&t.manifest_path, &manifest)?;
    manifest.records.clear();
    tracing::info!(
        "APA: {} head tasks, {} tail tasks, pool of {} head segments (mean {:.0} steps), n_aug {}",
        plan.heads.len(),
        plan.tails.len(),
        plan.pool.len(),
        plan.pool.iter().map(|s| s.end as f64).sum::<f64>() / plan.pool.len() as f64,
        t.settings.n_aug
    );
    Ok(manifest)
}

/// Attempts recorded per tail task, and whether each task's file is merged.
type Progress = (Vec<BTreeMap<usize, Record>>, Vec<bool>);

/// Per tail task: the attempts recorded so far, and whether its file was already merged.
fn progress(t: &Target, plan: &Plan) -> Result<Progress> {
    let mut records: Vec<BTreeMap<usize, Record>> = Vec::new();
    let mut done = vec![false; plan.tails.len()];
    for (k, tail) in plan.tails.iter().enumerate() {
        done[k] = tail_file(&t.out, tail.task).exists();
        let mut r = load_records(&t.out, tail.task)?;
        if done[k] && r.is_empty() {
            // Merged by an earlier run whose parts are gone: its attempts are in the manifest.
            let old = t.previous.iter().flat_map(|m| m.records.iter()).filter(|x| x.tail_task == tail.task.id());
            r = old.map(|x| (x.candidate, x.clone())).collect();
        }
        records.push(r);
    }
    Ok((records, done))
}

/// Merges each tail task's kept demos (candidate order) into its file, draws the contact sheet
/// and writes the complete manifest.
fn finish(
    t: &Target,
    plan: &Plan,
    records: &[BTreeMap<usize, Record>],
    done: &[bool],
    mut manifest: Manifest,
) -> Result<Manifest> {
    for (k, tail) in plan.tails.iter().enumerate() {
        let file = tail_file(&t.out, tail.task);
        let recs: Vec<&Record> = records[k].values().collect();
        let mut summary = summarize(tail.task, &tail.instruction, &recs);
        manifest.records.extend(records[k].values().cloned());
        if !done[k] {
            let parts = PartDir::create(parts_dir(&t.out, tail.task))?;
            let finished = parts.finished()?;
            let kept: Vec<usize> = records[k].iter().filter(|(_, r)| r.kept()).map(|(c, _)| *c).collect();
            if finished != kept {
                bail!("{}: demo parts {finished:?} do not match the kept attempts {kept:?}", parts.dir().display());
            }
            if summary.kept < t.settings.n_aug {
                tracing::warn!(
                    "{}: only {} of {} grafts kept after {} attempts",
                    tail.task.id(),
                    summary.kept,
                    t.settings.n_aug,
                    summary.tried
                );
            }
            if !kept.is_empty() {
                let header = parts.open(kept[0])?.header().clone();
                merge_parts(parts.dir(), &header, &file)?;
            }
        }
        summary.file = file.exists().then_some(file);
        manifest.tails.push(summary);
    }
    let files: Vec<PathBuf> = manifest.tails.iter().filter_map(|t| t.file.clone()).collect();
    if !files.is_empty() {
        manifest.sheet_rows = sheet::write(&files, &t.sheet_path)?;
        manifest.contact_sheet = Some(t.sheet_path.clone());
    }
    manifest.complete = true;
    write_json_atomic(&t.manifest_path, &manifest)?;
    // Only now: the attempt records of the parts directories are in the manifest.
    std::fs::remove_dir_all(t.out.join(".parts")).ok();
    Ok(manifest)
}

pub fn run(a: Args) -> Result<()> {
    let t = resolve(&a)?;
    if up_to_date(&t)? {
        return Ok(());
    }
    let started = Instant::now();
    let plan = plan::build(&t.cfg)?;
    let manifest = begin_manifest(&t, &plan)?;
    let exe = std::env::current_exe().context("locating the vla executable")?;
    let apa = &t.cfg.apa;
    let mut workers: Vec<Worker> =
        (0..apa.workers).map(|i| Worker::new(exe.clone(), i, apa.image_size, apa.fast_render)).collect();
    let (mut records, done) = progress(&t, &plan)?;
    let (heads, pairs) = if done.iter().all(|&d| d) {
        tracing::info!("every tail file exists; rebuilding the manifest only");
        (HashMap::new(), HashMap::new())
    } else {
        prepare_scenes(&mut workers[0], &plan, &t.out)?
    };
    let rounds = rounds::Rounds { plan: &plan, heads: &heads, pairs: &pairs, out: &t.out, settings: &t.settings };
    rounds.run(&mut workers, &mut records, &done)?;
    drop(workers);
    let manifest = finish(&t, &plan, &records, &done, manifest)?;
    print_report(&manifest);
    println!("{} in {:.0} s", t.out.display(), started.elapsed().as_secs_f64());
    Ok(())
}
