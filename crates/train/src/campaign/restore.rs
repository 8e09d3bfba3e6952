//! Committed evaluations standing for runs whose `runs/` are gone. A condition's
//! `from_records = "DIR"` (e.g. `docs/results/ltdata`, where a campaign's records are committed)
//! says its seed-0 run's evaluations are kept there: `DIR/<run>/eval.json` for the first
//! evaluation, `DIR/<run>@<evaluation>/eval.json` for each other. The run's train, select and
//! eval steps then count as done ("restored from DIR"), and so does a datagen or augment whose
//! every user is restored; the comparisons and the report read the restored files, and other
//! seeds' runs still train (on the datagen and augment they need, which then run). Before the
//! steps run, each record is copied into its evaluation directory (never over one already
//! there) and the restored steps' lines of `DIR/timings.jsonl` start a new timings log
//! (`cmd/campaign/prepare.rs`). Pure: which records a plan needs, and whether they exist, by
//! a function the caller gives.
use super::expand::{Check, Plan, Run, Step, StepKind};
use super::spec::{Condition, Spec};
use super::{CampaignError, Result};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// One record copied into a run's evaluation directory.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Restore {
    pub condition: String,
    /// The records directory (`from_records`).
    pub from: PathBuf,
    /// `DIR/<run>/eval.json` or `DIR/<run>@<evaluation>/eval.json`.
    pub record: PathBuf,
    /// Where the evaluation goes: the run's `eval` (or `eval-<evaluation>`) directory.
    pub eval_dir: PathBuf,
}

/// What serde cannot check about `from_records`: a restored run has evaluations and no export
/// (its checkpoint is not restored), and seed 0 is one of its seeds.
pub(super) fn check(spec: &Spec) -> std::result::Result<(), String> {
    for c in spec.condition.iter().filter(|c| c.from_records.is_some()) {
        if spec.evaluation.is_empty() {
            return Err(format!("condition {:?}: from_records needs an [[evaluation]] to restore", c.name));
        }
        if !spec.seeds_of(c).contains(&0) {
            return Err(format!(
                "condition {:?}: from_records restores the seed-0 run, which it does not train",
                c.name
            ));
        }
        if spec.export.iter().any(|x| x.condition == c.name) {
            return Err(format!(
                "condition {:?}: from_records restores evaluations, not the checkpoint its [[export]] needs",
                c.name
            ));
        }
    }
    Ok(())
}

/// The records of a condition's run (`None` unless it is a restored seed-0 run).
pub(super) fn records_of(spec: &Spec, c: &Condition, run: &Run, seed: u64) -> Option<Vec<Restore>> {
    let from = c.from_records.as_ref().filter(|_| seed == 0)?;
    let out = spec
        .evaluation
        .iter()
        .enumerate()
        .map(|(i, e)| {
            let (eval_dir, _) = super::expand::eval_of(run, i, e);
            let dir = if i == 0 { run.name.clone() } else { format!("{}@{}", run.name, e.name) };
            Restore {
                condition: c.name.clone(),
                from: from.clone(),
                record: from.join(dir).join("eval.json"),
                eval_dir,
            }
        })
        .collect();
    Some(out)
}

/// Marks as restored every datagen and augment whose users (the steps that need it, a datagen
/// growing another's files aside) are all restored.
pub(super) fn mark_inputs(steps: &mut [Step]) {
    loop {
        let mut changed = false;
        for i in 0..steps.len() {
            if !matches!(steps[i].kind, StepKind::Datagen | StepKind::Augment) || restored(&steps[i]).is_some() {
                continue;
            }
            let name = &steps[i].name;
            let users: Vec<&Step> =
                steps.iter().filter(|s| s.kind != StepKind::Datagen && s.needs.iter().any(|n| n == name)).collect();
            let from = match users.first().and_then(|u| restored(u)) {
                Some(f) if users.iter().all(|u| restored(u).is_some()) => f.to_path_buf(),
                _ => continue,
            };
            steps[i].check = Check::Restored { from };
            changed = true;
        }
        if !changed {
            return;
        }
    }
}

fn restored(s: &Step) -> Option<&Path> {
    match &s.check {
        Check::Restored { from } => Some(from),
        _ => None,
    }
}

/// Every record the plan restores must exist (`exists` tells); the first missing one named with
/// its path.
pub fn check_records(plan: &Plan, exists: &dyn Fn(&Path) -> bool) -> Result<()> {
    match plan.restores.iter().find(|r| !exists(&r.record)) {
        Some(r) => Err(CampaignError::Plan(format!(
            "condition {:?}: from_records = {}: no record {} (commit the run's records there, or drop from_records)",
            r.condition,
            r.from.display(),
            r.record.display()
        ))),
        None => Ok(()),
    }
}
