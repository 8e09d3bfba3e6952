//! `vla augment --config FILE`: Approaching-Phase Augmentation (paper §IV) of a long-tail set.
//!
//! Step 1 cuts the approach segment out of head-task demos of the training subset ([`plan`]);
//! Step 2 grafts each tail task's primary object into a head scene in the real simulator and
//! replays a segment there, re-rendering every frame ([`job`]); Step 3 gives the augmented demos
//! "approach the [target]" as their file's instruction (the trainer formats the originals). The
//! output, `data.augmented`, holds one LIBERO-layout file per tail task (`<task>_apa.hdf5`, n_aug
//! demos each, every demo tagged `apa_tail_task`), the grafted BDDL files (`bddl/`), the executed
//! actions of DART head demos (`executed/`), a contact sheet (`contact_sheet.png`) and
//! `apa-manifest.json` with the settings and every attempt ([`manifest`]).
//!
//! The simulator work runs in one [`sim::Pool`] of `vla sim-worker` processes: first a pass in
//! the head tasks' own scenes ([`scenes`]: their BDDL and layout, the tail BDDLs, the DART demos'
//! executed actions, [`executed`]), then the attempts in rounds ([`rounds`]): every tail task
//! tries as many candidate segments as it still needs, dropped grafts are replaced by the next
//! candidates in the next round, so the result depends on the seed only, not on worker timing.
//! Each attempt is saved as it finishes (a part file for a kept demo, a JSON record for every
//! attempt), so a killed run resumes; a finished directory with the same settings is a cache and
//! a rerun does nothing; other settings are refused.
mod executed;
mod job;
mod manifest;
mod plan;
mod rounds;
mod scenes;
mod sheet;

use crate::config::Config;
use anyhow::{bail, Context, Result};
use data::format::PartDir;
use data::json_io::{read_json, write_json_atomic};
use job::{Record, Sources};
use manifest::{print_report, Manifest};
use plan::{Plan, Settings};
use sim::{Pool, Processes};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(flatten)]
    pub config: super::config_args::ConfigArgs,
    #[command(flatten)]
    pub sim: super::sim_flags::SimLoopArgs,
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
    let cfg = load_config(&a.config.path, &a.config.set)?;
    let out = cfg
        .data
        .augmented
        .clone()
        .with_context(|| format!("{}: data.augmented is not set, so this config trains without augmentation and there is nothing to generate", a.config.path.display()))?;
    let settings = Settings { sim_loop: a.sim.sim_loop, ..Settings::of(&cfg) };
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

/// Step 2 in the simulator for the tail tasks not `done`: the pass in the head scenes, the
/// grafted BDDLs, the attempt rounds (adding every attempt to `records`).
fn simulate(t: &Target, plan: &Plan, records: &mut [BTreeMap<usize, Record>], done: &[bool]) -> Result<()> {
    let exe = std::env::current_exe().context("locating the vla executable")?;
    let pool = Pool::new(Processes::vla(exe), t.cfg.apa.workers);
    let sources = Sources::open(&plan.pool)?;
    let prepared = scenes::prepare(&pool, plan, &sources, &t.out, &t.settings)?;
    let pairs = scenes::write_grafts(plan, &prepared, &t.out)?;
    let heads = &prepared.heads;
    let rounds = rounds::Rounds { plan, heads, pairs: &pairs, sources: &sources, out: &t.out, settings: &t.settings };
    rounds.run(&pool, records, done)?;
    tracing::info!("{} simulator workers started", pool.spawns());
    Ok(())
}

pub fn run(a: Args) -> Result<()> {
    let t = resolve(&a)?;
    let _lock = crate::outputs::claim(&t.out, crate::outputs::Kind::Augment, "data.augmented")?;
    if up_to_date(&t)? {
        return Ok(());
    }
    let started = Instant::now();
    let plan = plan::build(&t.cfg)?;
    let manifest = manifest::begin(&t, &plan)?;
    let (mut records, done) = progress(&t, &plan)?;
    if done.iter().all(|&d| d) {
        tracing::info!("every tail file exists; rebuilding the manifest only");
    } else {
        simulate(&t, &plan, &mut records, &done)?;
    }
    let manifest = manifest::finish(&t, &plan, &records, &done, manifest)?;
    print_report(&manifest);
    println!("{} in {:.0} s", t.out.display(), started.elapsed().as_secs_f64());
    Ok(())
}
