//! The campaign file (`configs/campaign/*.toml`): what a whole experiment campaign is made of —
//! datasets to generate, APA augmentations, training conditions (a config plus `--set`
//! overrides) run under every training seed, checkpoint selection, evaluations on clean and
//! perturbed task sets, comparisons and the report. Parsed with serde (unknown keys refused) and
//! checked by [`Spec::check`] before any step runs; [`super::expand`] turns it into steps.
use super::{CampaignError, Result};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

#[derive(Debug, Clone, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Spec {
    pub campaign: CampaignSection,
    #[serde(default)]
    pub datagen: Vec<Datagen>,
    #[serde(default)]
    pub augment: Vec<Augment>,
    #[serde(default)]
    pub condition: Vec<Condition>,
    #[serde(default)]
    pub select: Option<Select>,
    #[serde(default)]
    pub evaluation: Vec<Evaluation>,
    #[serde(default)]
    pub compare: Vec<Compare>,
    #[serde(default)]
    pub report: Option<Report>,
    #[serde(default)]
    pub export: Vec<Export>,
}

#[derive(Debug, Clone, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct CampaignSection {
    /// What the campaign is for (printed with the plan).
    #[serde(default)]
    pub about: String,
    /// Where the timings log (`timings.jsonl`), the comparisons and the expanded plan go.
    pub state: PathBuf,
    /// Training seeds of every condition. Seed 0 is the config's run as written (its
    /// `train.seed` and `train.out`); seed s > 0 sets `train.seed = s` and trains into
    /// `<train.out>_s<s>` (the run `<condition>_s<s>`), reported under the condition's name as
    /// another training seed of it.
    #[serde(default = "default_seeds")]
    pub seeds: Vec<u64>,
}

fn default_seeds() -> Vec<u64> {
    vec![0]
}

/// `vla datagen --tasks TASKS --counts COUNTS --out OUT ARGS...`.
#[derive(Debug, Clone, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Datagen {
    pub name: String,
    pub tasks: String,
    pub counts: String,
    pub out: PathBuf,
    #[serde(default)]
    pub args: Vec<String>,
    /// Another datagen of this campaign whose task files this one grows (runs after it).
    #[serde(default)]
    pub after: Option<String>,
    #[serde(default)]
    pub cpus: Option<u32>,
    /// Expected wall time on the reference 2-core machine, for the estimate.
    #[serde(default)]
    pub minutes: Option<f64>,
}

/// `vla augment --config CONFIG --set ...`: APA's grafts of the demos of datagen `data`.
#[derive(Debug, Clone, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Augment {
    pub name: String,
    pub config: PathBuf,
    #[serde(default)]
    pub set: Vec<String>,
    pub data: String,
    #[serde(default)]
    pub cpus: Option<u32>,
    #[serde(default)]
    pub minutes: Option<f64>,
}

/// One training condition: `train --config CONFIG --set ...` on datagen `data` (and the APA
/// grafts of augment `augment`), once per campaign seed.
#[derive(Debug, Clone, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Condition {
    pub name: String,
    pub config: PathBuf,
    #[serde(default)]
    pub set: Vec<String>,
    pub data: String,
    #[serde(default)]
    pub augment: Option<String>,
    /// The campaign's seeds when absent.
    #[serde(default)]
    pub seeds: Option<Vec<u64>>,
    #[serde(default)]
    pub cpus: Option<u32>,
    #[serde(default)]
    pub minutes: Option<f64>,
    /// Committed records standing for the seed-0 run, whose `runs/` may be gone (e.g.
    /// `docs/results/ltdata`): `DIR/<name>/eval.json` for the first evaluation and
    /// `DIR/<name>@<evaluation>/eval.json` for each other ([`super::restore`]).
    #[serde(default)]
    pub from_records: Option<PathBuf>,
}

/// `vla select --run RUN --last LAST --episodes EPISODES ARGS...` for every run; without this
/// section the evaluations take each run's `last` checkpoint.
#[derive(Debug, Clone, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Select {
    pub last: usize,
    pub episodes: usize,
    #[serde(default)]
    pub args: Vec<String>,
    #[serde(default)]
    pub cpus: Option<u32>,
    #[serde(default)]
    pub minutes: Option<f64>,
}

/// `vla eval --checkpoint RUN/best --tasks TASKS --episodes .. --seeds .. --max-steps ..`
/// for every run. The first evaluation writes `RUN/eval`, any other `RUN/eval-<name>`.
#[derive(Debug, Clone, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Evaluation {
    pub name: String,
    /// A task set as `vla eval --tasks` takes it: `core`, `core@swap`, `core:1,4`; default the
    /// checkpoint's `[eval]` tasks.
    #[serde(default)]
    pub tasks: Option<String>,
    pub episodes: usize,
    #[serde(default = "default_eval_seeds")]
    pub seeds: String,
    /// Default the checkpoint's `[eval]` step limit.
    #[serde(default)]
    pub max_steps: Option<usize>,
    #[serde(default)]
    pub args: Vec<String>,
    /// Split into this many `vla eval --shard i/N` steps, then merged (`--merge`).
    #[serde(default = "one")]
    pub shards: usize,
    #[serde(default)]
    pub cpus: Option<u32>,
    #[serde(default)]
    pub minutes: Option<f64>,
}

fn default_eval_seeds() -> String {
    "0".into()
}

fn one() -> usize {
    1
}

/// `vla compare --exposed EXPOSED/eval --reference REFERENCE/eval`, per seed; `reference`
/// may also be an existing `eval.json` (a shipped model's evaluation), compared for every seed.
#[derive(Debug, Clone, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Compare {
    /// The step's name (`compare:<name>`); default the exposed condition's.
    #[serde(default)]
    pub name: Option<String>,
    pub exposed: String,
    pub reference: String,
    /// Which evaluation; default the first.
    #[serde(default)]
    pub evaluation: Option<String>,
    /// The reference's name in the output directory (`STATE/compare_<exposed>_vs_<label>`);
    /// default the reference condition's name, or `ref` for an `eval.json`.
    #[serde(default)]
    pub label: Option<String>,
}

/// `vla report --run NAME=EVAL ... --timings STATE/timings.jsonl --out OUT [--fill FILL]`,
/// every time the campaign runs (it takes seconds).
#[derive(Debug, Clone, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Report {
    pub out: PathBuf,
    #[serde(default)]
    pub fill: Option<PathBuf>,
    /// Conditions reported (every seed of each), and where among them an `extra` goes (by its
    /// NAME); default every condition, after the extras.
    #[serde(default)]
    pub runs: Option<Vec<String>>,
    /// Evaluations kept elsewhere, as `NAME=PATH` (e.g. a shipped model's `eval.json`).
    #[serde(default)]
    pub extra: Vec<String>,
    #[serde(default)]
    pub evaluation: Option<String>,
    /// Evaluations on perturbed task sets reported beside the clean one, each condition's under
    /// `NAME@EVALUATION` (`vla report` gives every layout its own verdicts and sets them side by
    /// side).
    #[serde(default)]
    pub layouts: Vec<String>,
    /// After the report, the files to commit copied into `out` (`vla campaign records`): each
    /// reported run's evaluation files under `<run>/` (`<run>@<evaluation>/` for a layout), every
    /// comparison's `compare.md` as `compare_*.md`, and the timings log.
    #[serde(default)]
    pub records: bool,
}

/// `vla export --checkpoint RUN/last --out OUT --eval RUN/eval ARGS...` of a condition's seed-0 run.
#[derive(Debug, Clone, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Export {
    pub condition: String,
    pub out: PathBuf,
    #[serde(default)]
    pub args: Vec<String>,
}

impl Spec {
    /// Reads a campaign file, applies `--set` overrides ([`super::overrides`]) and checks it.
    pub fn load(path: &Path, sets: &[String]) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| CampaignError::Io { path: path.into(), error: e })?;
        let bad = |message: String| CampaignError::Spec { path: path.into(), message };
        // Read straight from the text when nothing is overridden: its errors point at a line.
        let spec: Spec = if sets.is_empty() {
            toml::from_str(&text).map_err(|e| bad(e.to_string()))?
        } else {
            let mut doc: toml::Table = toml::from_str(&text).map_err(|e| bad(e.to_string()))?;
            for o in sets {
                super::overrides::apply(&mut doc, o).map_err(bad)?;
            }
            doc.try_into().map_err(|e: toml::de::Error| bad(e.to_string()))?
        };
        spec.check().map_err(|message| CampaignError::Spec { path: path.into(), message })?;
        Ok(spec)
    }

    /// What serde cannot check: names unique and well-formed, every reference to a datagen,
    /// augment, condition or evaluation resolving, counts positive.
    pub fn check(&self) -> std::result::Result<(), String> {
        let mut names: Vec<(&str, &str)> = Vec::new();
        let name = |kind: &'static str, n: &'static str, v: &str| -> std::result::Result<(), String> {
            if v.is_empty() || !v.chars().all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-') {
                return Err(format!("{kind}.{n} = {v:?}: use letters, digits, '_' and '-' only"));
            }
            Ok(())
        };
        for d in &self.datagen {
            name("datagen", "name", &d.name)?;
            names.push(("datagen", &d.name));
        }
        for a in &self.augment {
            name("augment", "name", &a.name)?;
            names.push(("augment", &a.name));
        }
        for c in &self.condition {
            name("condition", "name", &c.name)?;
            names.push(("condition", &c.name));
        }
        for e in &self.evaluation {
            name("evaluation", "name", &e.name)?;
            names.push(("evaluation", &e.name));
        }
        for (i, (k, n)) in names.iter().enumerate() {
            if names[..i].contains(&(k, n)) {
                return Err(format!("{k}.name = {n:?} is given twice"));
            }
        }
        let has = |k: &str, n: &str| names.contains(&(k, n));
        if self.campaign.seeds.is_empty() {
            return Err("campaign.seeds: give at least one training seed".into());
        }
        for (i, d) in self.datagen.iter().enumerate() {
            if let Some(a) = &d.after {
                if !self.datagen[..i].iter().any(|x| &x.name == a) {
                    return Err(format!("datagen {:?}: after = {a:?} names no datagen above it", d.name));
                }
            }
        }
        for a in &self.augment {
            if !has("datagen", &a.data) {
                return Err(format!("augment {:?}: data = {:?} names no datagen", a.name, a.data));
            }
        }
        for c in &self.condition {
            if !has("datagen", &c.data) {
                return Err(format!("condition {:?}: data = {:?} names no datagen", c.name, c.data));
            }
            if let Some(a) = &c.augment {
                if !has("augment", a) {
                    return Err(format!("condition {:?}: augment = {a:?} names no augment", c.name));
                }
            }
            if c.seeds.as_ref().is_some_and(|s| s.is_empty()) {
                return Err(format!("condition {:?}: seeds = []: leave it out for the campaign's", c.name));
            }
        }
        if let Some(s) = &self.select {
            if s.last == 0 || s.episodes == 0 {
                return Err("select.last and select.episodes must be at least 1".into());
            }
        }
        for e in &self.evaluation {
            if e.episodes == 0 || e.max_steps == Some(0) || e.shards == 0 {
                return Err(format!("evaluation {:?}: episodes, max_steps and shards must be at least 1", e.name));
            }
        }
        let eval_ok = |e: &Option<String>, what: String| match e {
            Some(e) if !has("evaluation", e) => Err(format!("{what}: evaluation = {e:?} names no evaluation")),
            _ => Ok(()),
        };
        for c in &self.compare {
            if !has("condition", &c.exposed) {
                return Err(format!("compare: exposed = {:?} names no condition", c.exposed));
            }
            if !has("condition", &c.reference) && !c.reference.ends_with(".json") {
                return Err(format!(
                    "compare: reference = {:?} names no condition (nor an eval.json file)",
                    c.reference
                ));
            }
            eval_ok(&c.evaluation, format!("compare {:?}", c.exposed))?;
            if let Some(l) = &c.label {
                name("compare", "label", l)?;
            }
        }
        if !self.compare.is_empty() && self.evaluation.is_empty() {
            return Err("compare needs an [[evaluation]]".into());
        }
        if let Some(r) = &self.report {
            if self.evaluation.is_empty() {
                return Err("report needs an [[evaluation]]".into());
            }
            for x in &r.extra {
                if !x.contains('=') {
                    return Err(format!("report.extra: {x:?}: give NAME=PATH"));
                }
            }
            for n in r.runs.iter().flatten() {
                if !has("condition", n) && !r.extra.iter().any(|x| x.split('=').next() == Some(n.as_str())) {
                    return Err(format!("report.runs: {n:?} names no condition (nor a report.extra NAME)"));
                }
            }
            eval_ok(&r.evaluation, "report".into())?;
            for l in &r.layouts {
                match self.evaluation.iter().find(|e| &e.name == l) {
                    None => return Err(format!("report.layouts: {l:?} names no evaluation")),
                    Some(e) if !e.tasks.as_deref().is_some_and(|t| t.contains('@')) => {
                        return Err(format!(
                            "report.layouts: evaluation {l:?} runs the clean tasks {}; list only perturbed ones (e.g. core@swap)",
                            e.tasks.as_deref().unwrap_or("of each checkpoint's [eval]")
                        ))
                    }
                    Some(_) => {}
                }
            }
        }
        for x in &self.export {
            if !has("condition", &x.condition) {
                return Err(format!("export: condition = {:?} names no condition", x.condition));
            }
        }
        super::restore::check(self)
    }

    /// The seeds condition `c` trains with.
    pub fn seeds_of<'a>(&'a self, c: &'a Condition) -> &'a [u64] {
        c.seeds.as_deref().unwrap_or(&self.campaign.seeds)
    }
}

#[cfg(test)]
#[path = "spec_tests.rs"]
mod tests;
