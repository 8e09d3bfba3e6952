//! The plan of a campaign file: the file checked, each condition's config read (with its
//! overrides) for the paths of its run, the steps expanded; and the plan printed for
//! `--dry-run`, with each step's status and the compute left.
use crate::campaign::complete::{status, Status};
use crate::campaign::estimate::{estimate, hm};
use crate::campaign::restore::check_records;
use crate::campaign::{expand, Plan, RunPaths, Spec};
use crate::config::{apply_override, Config};
use anyhow::{Context, Result};
use std::path::Path;

/// A config's run paths after its overrides, checked by the config's own serde types (unknown
/// keys and wrong types refused). Paths are not checked: the data may be a step still to run.
fn resolve(cfg: &Path, set: &[String]) -> crate::campaign::Result<RunPaths> {
    let bad = |message: String| crate::campaign::CampaignError::Spec { path: cfg.to_path_buf(), message };
    let text = std::fs::read_to_string(cfg)
        .map_err(|error| crate::campaign::CampaignError::Io { path: cfg.to_path_buf(), error })?;
    let mut doc: toml::Table = toml::from_str(&text).map_err(|e| bad(e.to_string()))?;
    for o in set {
        apply_override(&mut doc, o).map_err(|e| bad(e.to_string()))?;
    }
    let c: Config = doc.try_into().map_err(|e: toml::de::Error| bad(e.to_string()))?;
    Ok(RunPaths { root: c.data.root, augmented: c.data.augmented, out: c.train.out })
}

/// The plan of `file` with `--set` overrides; every record a restored run needs must exist.
pub fn load(file: &Path, eval_shards: Option<usize>, sets: &[String]) -> Result<Plan> {
    let spec = Spec::load(file, sets)?;
    let plan = expand(&spec, eval_shards, &mut resolve).with_context(|| format!("expanding {}", file.display()))?;
    check_records(&plan, &|p: &Path| p.is_file()).with_context(|| format!("checking {}", file.display()))?;
    Ok(plan)
}

/// The timings records of the campaign's log, when it has one.
pub fn log(plan: &Plan) -> Result<Vec<crate::report::timings::StepRecord>> {
    let p = plan.timings();
    if !p.exists() {
        return Ok(Vec::new());
    }
    Ok(crate::report::timings::Timings::load(&p)?.records)
}

pub fn print(plan: &Plan) -> Result<()> {
    let st: Vec<Status> = plan.steps.iter().map(|s| status(&s.check)).collect();
    let est = estimate(plan, &st, &log(plan)?);
    if !plan.about.is_empty() {
        println!("{}", plan.about.trim());
    }
    let width = plan.steps.iter().map(|s| s.name.len()).max().unwrap_or(0);
    for (s, st) in plan.steps.iter().zip(&st) {
        let what = match st {
            Status::Complete => "done   ".to_string(),
            Status::Partial(_) => "resume ".to_string(),
            Status::Missing => "run    ".to_string(),
            Status::Always => "always ".to_string(),
            Status::Restored(_) => "done   ".to_string(),
        };
        let left = est.steps.iter().find(|e| e.name == s.name).map(|e| e.minutes.map_or("?".into(), hm));
        println!(
            "{what}{:<width$}  {:>6}  {} cpu  vla {}",
            s.name,
            left.unwrap_or_default(),
            s.cpus,
            s.args_now().join(" ")
        );
        match st {
            Status::Partial(why) => println!("       {:<width$}  ({why})", ""),
            Status::Restored(from) => println!("       {:<width$}  (restored from {})", "", from.display()),
            _ => {}
        }
    }
    let done = st.iter().filter(|s| s.is_complete()).count();
    println!(
        "{done} of {} steps done; left: {} h:mm of wall time one step after another, {} h:mm of CPU time{}",
        plan.steps.len(),
        hm(est.wall_min),
        hm(est.cpu_min),
        if est.unknown > 0 { format!(", and {} steps with no estimate", est.unknown) } else { String::new() }
    );
    Ok(())
}
