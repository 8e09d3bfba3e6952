//! A campaign file expanded into its steps: each a `vla` command line with the steps it needs
//! first, the CPUs it keeps busy, the check that tells its output complete, and its expected
//! minutes. Pure: the configs' paths come from a `resolve` function (the command reads the
//! config files; the tests give fixed paths), and nothing is run or read here.
//!
//! Naming follows the headline runs' older step logs (docs/results/ltdata/timings.jsonl), so
//! they keep meaning the same steps: `datagen:<name>`, `augment:<name>`, `train:<run>`,
//! `select:<run>`, `eval:<run>` (the first evaluation; others `eval:<run>@<evaluation>`),
//! `compare:<name>`, `report`, `records`, where a run is a condition's name, with `_s<seed>` for
//! seeds other than 0. A sharded evaluation is `eval:<run>#<i>/<N>` per shard and its merge is
//! `eval:<run>`. Restored runs (`from_records`) keep their steps, marked done ([`super::restore`]).
use super::evals::{compare_steps, eval_steps};
use super::report_step::{records_step, report_step};
use super::restore::{mark_inputs, records_of, Restore};
use super::spec::{Condition, Evaluation, Spec};
use super::{CampaignError, Result};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum StepKind {
    Datagen,
    Augment,
    Train,
    Select,
    Eval,
    EvalShard,
    Merge,
    Compare,
    Export,
    Report,
    Records,
}

/// How a step's output is known complete ([`super::complete`]).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(tag = "check", rename_all = "snake_case")]
pub enum Check {
    /// Every task's file holds its demos, none half-made.
    Datagen { out: PathBuf, tasks: String, counts: String },
    /// `apa-manifest.json` says complete.
    Augment { out: PathBuf },
    /// The `last` checkpoint has trained every step it was asked for.
    Train { run: PathBuf },
    /// A file the program writes last (`best`, `eval.json`, `compare.md`, `provenance.json`).
    File { path: PathBuf },
    /// Never skipped (the report: seconds, and it reads everything else).
    Always,
    /// Done: committed records stand for its output ([`super::restore`]).
    Restored { from: PathBuf },
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Step {
    pub name: String,
    pub kind: StepKind,
    /// The `vla` arguments (`train ...`, `eval ...`).
    pub args: Vec<String>,
    /// `--resume` is added when this file exists (a run's `last` pointer).
    pub resume_if: Option<PathBuf>,
    pub needs: Vec<String>,
    pub cpus: u32,
    /// Expected wall time on the reference machine, when the campaign file gives one.
    pub minutes: Option<f64>,
    pub check: Check,
}

impl Step {
    /// The arguments as they run now: `--resume` once the run has a checkpoint.
    pub fn args_now(&self) -> Vec<String> {
        let mut a = self.args.clone();
        if self.resume_if.as_ref().is_some_and(|p| p.exists()) {
            a.push("--resume".into());
        }
        a
    }
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Plan {
    pub about: String,
    pub state: PathBuf,
    pub steps: Vec<Step>,
    /// The records copied into restored runs before any step runs.
    #[serde(default)]
    pub restores: Vec<Restore>,
    /// Datagens that start from another's task files (`after`).
    #[serde(default)]
    pub grows: Vec<Grow>,
}

/// A datagen into a directory that does not exist yet starts from the task files of the
/// datagen it comes after (`vla datagen` grows each to its count, after checking that every
/// stored demo is its slot's under the same `--seed`).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Grow {
    pub step: String,
    pub from: PathBuf,
    pub out: PathBuf,
}

impl Plan {
    pub fn step(&self, name: &str) -> Option<&Step> {
        self.steps.iter().find(|s| s.name == name)
    }

    pub fn timings(&self) -> PathBuf {
        self.state.join("timings.jsonl")
    }
}

/// What a config file (with `--set` overrides) says about its run's paths.
#[derive(Debug, Clone, PartialEq)]
pub struct RunPaths {
    pub root: PathBuf,
    pub augmented: Option<PathBuf>,
    pub out: PathBuf,
}

/// The `--workers N` of a command line, if any.
pub(super) fn workers(args: &[String]) -> Option<u32> {
    args.windows(2).find(|w| w[0] == "--workers").and_then(|w| w[1].parse().ok())
}

fn sets(set: &[String]) -> Vec<String> {
    set.iter().flat_map(|s| ["--set".to_string(), s.clone()]).collect()
}

pub(super) fn s(p: &Path) -> String {
    p.display().to_string()
}

/// A run of a condition under one seed.
pub(super) struct Run {
    pub(super) name: String,
    pub(super) out: PathBuf,
}

pub(super) fn run_of(c: &Condition, base: &Path, seed: u64) -> Run {
    if seed == 0 {
        Run { name: c.name.clone(), out: base.to_path_buf() }
    } else {
        Run { name: format!("{}_s{seed}", c.name), out: PathBuf::from(format!("{}_s{seed}", base.display())) }
    }
}

/// The directory and step name of evaluation `i` (0 = the first) of a run.
pub(super) fn eval_of(run: &Run, i: usize, e: &Evaluation) -> (PathBuf, String) {
    if i == 0 {
        (run.out.join("eval"), format!("eval:{}", run.name))
    } else {
        (run.out.join(format!("eval-{}", e.name)), format!("eval:{}@{}", run.name, e.name))
    }
}

pub(super) struct Builder {
    pub(super) steps: Vec<Step>,
}

impl Builder {
    pub(super) fn has(&self, name: &str) -> bool {
        self.steps.iter().any(|s| s.name == name)
    }
    pub(super) fn push(&mut self, step: Step) -> Result<()> {
        if self.has(&step.name) {
            return Err(CampaignError::Plan(format!("two steps are named {}", step.name)));
        }
        self.steps.push(step);
        Ok(())
    }
    /// Datagen `name`'s step (after the one whose files it grows), unless placed already: each
    /// goes just before its first user, so a datagen only later runs need waits for them.
    fn place_datagen(&mut self, pending: &mut [Option<Step>], spec: &Spec, name: &str) -> Result<()> {
        let Some(i) = spec.datagen.iter().position(|d| d.name == name) else { return Ok(()) };
        if let Some(a) = &spec.datagen[i].after {
            self.place_datagen(pending, spec, a)?;
        }
        match pending[i].take() {
            Some(st) => self.push(st),
            None => Ok(()),
        }
    }
}

/// The campaign's steps in an order that runs each after what it needs. `eval_shards`
/// overrides every evaluation's `shards` (`--eval-shards`).
pub fn expand(
    spec: &Spec,
    eval_shards: Option<usize>,
    resolve: &mut dyn FnMut(&Path, &[String]) -> Result<RunPaths>,
) -> Result<Plan> {
    let mut b = Builder { steps: Vec::new() };
    let plan_err = |m: String| CampaignError::Plan(m);
    let mut datagens = Vec::new();
    let mut grows = Vec::new();
    for d in &spec.datagen {
        let mut args = vec!["datagen".into(), "--tasks".into(), d.tasks.clone(), "--counts".into(), d.counts.clone()];
        args.extend(["--out".into(), s(&d.out)]);
        args.extend(d.args.iter().cloned());
        if let Some(from) = d.after.as_ref().and_then(|a| spec.datagen.iter().find(|x| &x.name == a)) {
            grows.push(Grow { step: format!("datagen:{}", d.name), from: from.out.clone(), out: d.out.clone() });
        }
        datagens.push(Some(Step {
            name: format!("datagen:{}", d.name),
            kind: StepKind::Datagen,
            cpus: d.cpus.or(workers(&d.args)).unwrap_or(1),
            minutes: d.minutes,
            check: Check::Datagen { out: d.out.clone(), tasks: d.tasks.clone(), counts: d.counts.clone() },
            needs: d.after.iter().map(|a| format!("datagen:{a}")).collect(),
            resume_if: None,
            args,
        }));
    }
    let datagen_out = |name: &str| spec.datagen.iter().find(|d| d.name == name).map(|d| d.out.clone());
    // The augments' outputs, resolved once; each step is placed before its first user.
    let mut aug_out = Vec::new();
    for a in &spec.augment {
        let p = resolve(&a.config, &a.set)?;
        let want = datagen_out(&a.data).unwrap_or_default();
        if p.root != want {
            return Err(plan_err(format!(
                "augment {:?}: {} reads data.root = {} but data = {:?} writes {} (add --set data.root=...)",
                a.name,
                a.config.display(),
                p.root.display(),
                a.data,
                want.display()
            )));
        }
        let out = p.augmented.ok_or_else(|| {
            plan_err(format!("augment {:?}: {} has no data.augmented to write", a.name, a.config.display()))
        })?;
        aug_out.push(out);
    }
    let bases: Vec<RunPaths> = spec.condition.iter().map(|c| resolve(&c.config, &c.set)).collect::<Result<_>>()?;
    for (c, p) in spec.condition.iter().zip(&bases) {
        let want = datagen_out(&c.data).unwrap_or_default();
        if p.root != want {
            return Err(plan_err(format!(
                "condition {:?}: {} trains on data.root = {} but data = {:?} writes {} (add --set data.root=...)",
                c.name,
                c.config.display(),
                p.root.display(),
                c.data,
                want.display()
            )));
        }
        let ai = c.augment.as_ref().and_then(|a| spec.augment.iter().position(|x| &x.name == a));
        match (ai, &p.augmented) {
            (Some(i), Some(got)) if got == &aug_out[i] => {}
            (Some(i), got) => {
                return Err(plan_err(format!(
                    "condition {:?}: data.augmented = {} but augment {:?} writes {}",
                    c.name,
                    got.as_ref().map_or("none".into(), |g| g.display().to_string()),
                    spec.augment[i].name,
                    aug_out[i].display()
                )))
            }
            (None, Some(got)) => {
                return Err(plan_err(format!(
                    "condition {:?}: trains on the APA grafts in {} but names no augment that makes them",
                    c.name,
                    got.display()
                )))
            }
            (None, None) => {}
        }
    }
    let shards_of = |e: &Evaluation| eval_shards.unwrap_or(e.shards).max(1);
    let mut all_seeds: Vec<u64> = Vec::new();
    for c in &spec.condition {
        for &sd in spec.seeds_of(c) {
            if !all_seeds.contains(&sd) {
                all_seeds.push(sd);
            }
        }
    }
    let mut compares = compare_steps(spec, &bases)?;
    let mut restores = Vec::new();
    for &seed in &all_seeds {
        for (c, p) in spec.condition.iter().zip(&bases) {
            if !spec.seeds_of(c).contains(&seed) {
                continue;
            }
            if let Some(i) = c.augment.as_ref().and_then(|a| spec.augment.iter().position(|x| &x.name == a)) {
                let a = &spec.augment[i];
                let name = format!("augment:{}", a.name);
                if !b.has(&name) {
                    b.place_datagen(&mut datagens, spec, &a.data)?;
                    let mut args = vec!["augment".into(), "--config".into(), s(&a.config)];
                    args.extend(sets(&a.set));
                    b.push(Step {
                        name,
                        kind: StepKind::Augment,
                        args,
                        resume_if: None,
                        needs: vec![format!("datagen:{}", a.data)],
                        cpus: a.cpus.unwrap_or(1),
                        minutes: a.minutes,
                        check: Check::Augment { out: aug_out[i].clone() },
                    })?;
                }
            }
            let run = run_of(c, &p.out, seed);
            let mut args = vec!["train".into(), "--config".into(), s(&c.config)];
            args.extend(sets(&c.set));
            if seed != 0 {
                args.extend(["--set".into(), format!("train.seed={seed}")]);
                args.extend(["--set".into(), format!("train.out={}", run.out.display())]);
            }
            let mut needs = vec![format!("datagen:{}", c.data)];
            needs.extend(c.augment.iter().map(|a| format!("augment:{a}")));
            b.place_datagen(&mut datagens, spec, &c.data)?;
            let first_run_step = b.steps.len();
            b.push(Step {
                name: format!("train:{}", run.name),
                kind: StepKind::Train,
                args,
                resume_if: Some(run.out.join("last")),
                needs,
                cpus: c.cpus.unwrap_or(2),
                minutes: c.minutes,
                check: Check::Train { run: run.out.clone() },
            })?;
            let mut ckpt_step = format!("train:{}", run.name);
            let mut ckpt = run.out.join("last");
            if let Some(sel) = &spec.select {
                let mut args = vec!["select".into(), "--run".into(), s(&run.out), "--last".into()];
                args.extend([sel.last.to_string(), "--episodes".into(), sel.episodes.to_string()]);
                args.extend(sel.args.iter().cloned());
                b.push(Step {
                    name: format!("select:{}", run.name),
                    kind: StepKind::Select,
                    cpus: sel.cpus.or(workers(&sel.args)).unwrap_or(1),
                    minutes: sel.minutes,
                    check: Check::File { path: run.out.join("best") },
                    needs: vec![ckpt_step],
                    resume_if: None,
                    args,
                })?;
                ckpt_step = format!("select:{}", run.name);
                ckpt = run.out.join("best");
            }
            for (i, e) in spec.evaluation.iter().enumerate() {
                eval_steps(&mut b, &run, i, e, shards_of(e), &ckpt, &ckpt_step)?;
            }
            if let Some(r) = records_of(spec, c, &run, seed) {
                let from = c.from_records.clone().unwrap_or_default();
                for st in &mut b.steps[first_run_step..] {
                    st.check = Check::Restored { from: from.clone() };
                }
                restores.extend(r);
            }
            let (ready, pending): (Vec<Step>, Vec<Step>) =
                compares.into_iter().partition(|st| st.needs.iter().all(|n| b.has(n)));
            compares = pending;
            for st in ready {
                b.push(st)?;
            }
        }
    }
    if let Some(st) = compares.first() {
        return Err(plan_err(format!("{} compares a run no condition trains ({:?})", st.name, st.needs)));
    }
    for d in &spec.datagen {
        b.place_datagen(&mut datagens, spec, &d.name)?;
    }
    mark_inputs(&mut b.steps);
    for x in &spec.export {
        let (c, p) = spec.condition.iter().zip(&bases).find(|(c, _)| c.name == x.condition).expect("checked");
        let run = run_of(c, &p.out, 0);
        let ck = if spec.select.is_some() { run.out.join("best") } else { run.out.join("last") };
        let mut args = vec!["export".into(), "--checkpoint".into(), s(&ck), "--out".into(), s(&x.out)];
        args.extend(["--eval".into(), s(&run.out.join("eval"))]);
        args.extend(x.args.iter().cloned());
        b.push(Step {
            name: format!("export:{}", c.name),
            kind: StepKind::Export,
            args,
            resume_if: None,
            needs: vec![format!("eval:{}", run.name)],
            cpus: 1,
            minutes: Some(0.5),
            check: Check::File { path: x.out.join("provenance.json") },
        })?;
    }
    if let Some(st) = report_step(spec, &bases, &b) {
        b.push(st)?;
    }
    if let Some(st) = records_step(spec, &bases, &b) {
        b.push(st)?;
    }
    Ok(Plan { about: spec.campaign.about.clone(), state: spec.campaign.state.clone(), steps: b.steps, restores, grows })
}

#[cfg(test)]
#[path = "expand_tests.rs"]
mod tests;
