//! What `vla augment` reports and leaves behind: the per-tail-task summary ([`TailSummary`]), the
//! manifest `apa-manifest.json` ([`Manifest`]: settings, pool, every attempt's record, the
//! contact sheet), written incomplete when a run starts ([`begin`]) and complete at the end
//! ([`finish`], which also merges each tail task's kept demos into its file), and the printed
//! table ([`print_report`]).
use super::job::Record;
use super::plan::{self, Plan, Settings};
use super::{parts_dir, sheet, tail_file, Target};
use anyhow::{bail, Result};
use data::apa::{DropReason, Verdict};
use data::format::{merge_parts, PartDir};
use data::json_io::write_json_atomic;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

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
    /// The control loop of this run's grafts (`rust` or `python`; absent in older manifests).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sim_loop: Option<String>,
    pub complete: bool,
    pub tails: Vec<TailSummary>,
    pub pool: Vec<plan::Segment>,
    pub unsegmented: Vec<String>,
    pub records: Vec<Record>,
    pub contact_sheet: Option<PathBuf>,
    pub sheet_rows: Vec<sheet::Row>,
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

pub(super) fn print_report(m: &Manifest) {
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

/// Writes the manifest of a run in progress (complete = false, the earlier run's records kept
/// until this one ends) and returns it with its records cleared, to be filled at the end.
pub(super) fn begin(t: &Target, plan: &Plan) -> Result<Manifest> {
    for u in &plan.unsegmented {
        tracing::warn!("Step 1: {u}");
    }
    let mut manifest = Manifest {
        settings: t.settings.clone(),
        sim_loop: Some(t.settings.sim_loop.name().to_string()),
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

/// Merges tail task `tail`'s kept demos (`records`, candidate order) into `file`, after checking
/// that every kept attempt, and nothing else, left a part file.
fn merge_tail(t: &Target, tail: &plan::TailTask, records: &BTreeMap<usize, Record>, file: &Path) -> Result<()> {
    let parts = PartDir::create(parts_dir(&t.out, tail.task))?;
    let finished = parts.finished()?;
    let kept: Vec<usize> = records.iter().filter(|(_, r)| r.kept()).map(|(c, _)| *c).collect();
    if finished != kept {
        bail!("{}: demo parts {finished:?} do not match the kept attempts {kept:?}", parts.dir().display());
    }
    if kept.len() < t.settings.n_aug {
        tracing::warn!(
            "{}: only {} of {} grafts kept after {} attempts",
            tail.task.id(),
            kept.len(),
            t.settings.n_aug,
            records.len()
        );
    }
    if let Some(&first) = kept.first() {
        let header = parts.open(first)?.header().clone();
        merge_parts(parts.dir(), &header, file)?;
    }
    Ok(())
}

/// Merges each tail task's kept demos into its file (the tasks not `done`), draws the contact
/// sheet and writes the complete manifest.
pub(super) fn finish(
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
            merge_tail(t, tail, &records[k], &file)?;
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
