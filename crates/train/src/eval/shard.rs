//! Evaluation shards: one evaluation split over processes or machines, then merged back.
//!
//! `vla eval --shard i/N` runs the episodes of the plan whose position in it (task-major, then
//! seed, then episode; [`super::plan::Plan`]) is `i - 1` modulo `N`, so every shard gets a share
//! of every task and the shards together are the plan, each episode once. A shard writes an
//! ordinary evaluation directory whose `eval_config.json` names its shard (a rerun with another
//! shard is refused like any other change of settings) and whose report counts only its own
//! episodes.
//!
//! `vla eval --merge DIR,DIR,...` takes the same protocol flags as the unsharded evaluation and
//! the N shard directories `1/N` ... `N/N`: it checks each shard was recorded under that very
//! protocol, that each holds exactly its share and every one of it, and writes into `--out` the
//! `episodes.jsonl` (in plan order, through a temporary name), `eval_config.json`, `eval.json`,
//! `eval.md` and `success.png` an unsharded `vla eval` would have written: the same records and
//! the same summary, built by the same code ([`super::summary::summarize`]). Only the wall-clock
//! fields of the records (and `last_run`, which describes one invocation) differ between any two
//! runs of an evaluation, sharded or not.
use super::driver::{write_report, EvalSettings, Evaluated};
use super::error::{EvalError, Result};
use super::plan::{EpisodeKey, Plan};
use super::policy::PolicySource;
use super::record::{parse_lines, EpisodeRecord, Manifest};
use super::runner::RunReport;
use super::summary::summarize;
use data::analysis::groups::Grouping;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Shard `index` of `count` (1-based: `1/2` and `2/2`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

impl Shard {
    /// `i/N` with `1 <= i <= N`.
    pub fn parse(s: &str) -> Result<Self> {
        let bad = || EvalError::Plan(format!("--shard {s:?}: give i/N with 1 <= i <= N, e.g. 1/2"));
        let (i, n) = s.trim().split_once('/').ok_or_else(bad)?;
        let (index, count) =
            (i.trim().parse::<usize>().map_err(|_| bad())?, n.trim().parse::<usize>().map_err(|_| bad())?);
        if index == 0 || count == 0 || index > count {
            return Err(bad());
        }
        Ok(Self { index, count })
    }

    /// Whether the plan's episode at position `position` belongs to this shard.
    pub fn owns(&self, position: usize) -> bool {
        position % self.count == self.index - 1
    }

    /// The plan restricted to this shard's episodes (the same tasks, seeds and step limit).
    pub fn select(&self, mut plan: Plan) -> Plan {
        plan.jobs = plan.jobs.into_iter().enumerate().filter(|(p, _)| self.owns(*p)).map(|(_, j)| j).collect();
        plan
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

/// One shard directory as read for a merge.
struct ShardDir {
    dir: PathBuf,
    shard: Shard,
    records: Vec<EpisodeRecord>,
}

/// Reads `dir`'s manifest and records, and checks the manifest is `unsharded`'s with a shard.
fn read_shard(dir: &Path, unsharded: &Manifest) -> Result<ShardDir> {
    let mpath = dir.join("eval_config.json");
    let text = std::fs::read_to_string(&mpath).map_err(EvalError::io(&mpath))?;
    let m: Manifest = serde_json::from_str(&text).map_err(|e| EvalError::Parse {
        path: mpath.clone(),
        line: None,
        message: format!("{e} (not an evaluation directory written by `vla eval --shard`?)"),
    })?;
    let label = m.shard.clone().ok_or_else(|| {
        EvalError::Plan(format!(
            "{}: not a shard (its eval_config.json has no shard; was it run with --shard i/N?)",
            dir.display()
        ))
    })?;
    let shard = Shard::parse(&label).map_err(|_| EvalError::Parse {
        path: mpath.clone(),
        line: None,
        message: format!("shard {label:?} is not i/N"),
    })?;
    Manifest { shard: None, ..m }.check_matches(unsharded, &mpath)?;
    let epath = dir.join("episodes.jsonl");
    let text = match std::fs::read_to_string(&epath) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => String::new(),
        Err(e) => return Err(EvalError::io(&epath)(e)),
    };
    let (records, _) = parse_lines(&epath, &text)?;
    Ok(ShardDir { dir: dir.to_path_buf(), shard, records })
}

/// Checks the shard directories are `1/N` ... `N/N`, each once.
fn check_cover(shards: &[ShardDir]) -> Result<()> {
    let n =
        shards.first().map(|s| s.shard.count).ok_or_else(|| EvalError::Plan("--merge: no shard directories".into()))?;
    let mut seen: BTreeMap<usize, &Path> = BTreeMap::new();
    for s in shards {
        if s.shard.count != n {
            return Err(EvalError::Plan(format!(
                "--merge: {} is shard {} but {} is one of {n}; merge the shards of one split",
                s.dir.display(),
                s.shard,
                shards[0].dir.display()
            )));
        }
        if let Some(other) = seen.insert(s.shard.index, &s.dir) {
            return Err(EvalError::Plan(format!(
                "--merge: {} and {} are both shard {}",
                other.display(),
                s.dir.display(),
                s.shard
            )));
        }
    }
    let absent: Vec<String> = (1..=n).filter(|i| !seen.contains_key(i)).map(|i| format!("{i}/{n}")).collect();
    if !absent.is_empty() {
        return Err(EvalError::Plan(format!("--merge: shard {} not given", absent.join(", "))));
    }
    Ok(())
}

/// The merged records of `plan`, keyed, after checking each shard holds exactly its own share
/// (a record of another shard's episode or outside the plan is refused) and all of it.
fn collect(plan: &Plan, shards: &[ShardDir]) -> Result<BTreeMap<EpisodeKey, EpisodeRecord>> {
    let owner: BTreeMap<EpisodeKey, usize> = plan.jobs.iter().enumerate().map(|(p, j)| (plan.key(j), p)).collect();
    let mut merged = BTreeMap::new();
    for s in shards {
        let mut mine: BTreeMap<EpisodeKey, EpisodeRecord> = BTreeMap::new();
        for r in &s.records {
            match owner.get(&r.key()) {
                Some(&p) if s.shard.owns(p) => {
                    // A later record of a key replaces an earlier one, as in `EpisodeLog`.
                    mine.insert(r.key(), r.clone());
                }
                _ => {
                    return Err(EvalError::Plan(format!(
                        "--merge: {} (shard {}) holds {} seed {} episode {}, which is not one of its episodes under this protocol",
                        s.dir.display(),
                        s.shard,
                        r.task,
                        r.seed,
                        r.episode
                    )))
                }
            }
        }
        let want = owner.values().filter(|&&p| s.shard.owns(p)).count();
        if mine.len() != want {
            return Err(EvalError::Plan(format!(
                "--merge: {} (shard {}) has {} of its {want} episodes; finish it first (the same `vla eval --shard {}` again)",
                s.dir.display(),
                s.shard,
                mine.len(),
                s.shard
            )));
        }
        merged.extend(mine);
    }
    Ok(merged)
}

/// Writes `records` as `out/episodes.jsonl` in plan order, through a temporary name.
fn write_records(plan: &Plan, records: &BTreeMap<EpisodeKey, EpisodeRecord>, out: &Path) -> Result<()> {
    let path = out.join("episodes.jsonl");
    let mut bytes = Vec::new();
    for j in &plan.jobs {
        if let Some(r) = records.get(&plan.key(j)) {
            let line = serde_json::to_vec(r).map_err(|e| EvalError::Parse {
                path: path.clone(),
                line: None,
                message: e.to_string(),
            })?;
            bytes.extend(line);
            bytes.push(b'\n');
        }
    }
    crate::rundir::write_atomic(&path, &bytes)
        .map_err(|e| EvalError::Io { path: path.clone(), error: std::io::Error::other(format!("{e:#}")) })
}

/// Merges the shard directories `dirs` of the unsharded evaluation `s` into `s.run.out` (see
/// the module header). `s.manifest` must be the unsharded manifest and `s.plan` the whole plan.
/// An output directory that already holds episodes is refused unless it holds exactly what the
/// merge writes (a merge run twice).
pub fn merge(s: &EvalSettings, dirs: &[PathBuf], source: &dyn PolicySource, grouping: &Grouping) -> Result<Evaluated> {
    let shards = dirs.iter().map(|d| read_shard(d, &s.manifest)).collect::<Result<Vec<_>>>()?;
    check_cover(&shards)?;
    let records = collect(&s.plan, &shards)?;
    let out = &s.run.out;
    std::fs::create_dir_all(out).map_err(EvalError::io(out))?;
    s.manifest.write_or_check(&out.join("eval_config.json"))?;
    let existing = out.join("episodes.jsonl");
    if let Ok(text) = std::fs::read_to_string(&existing) {
        let (old, _) = parse_lines(&existing, &text)?;
        let old: BTreeMap<EpisodeKey, EpisodeRecord> = old.into_iter().map(|r| (r.key(), r)).collect();
        if !old.is_empty() && old != records {
            return Err(EvalError::Plan(format!(
                "--merge: {} already holds {} episodes that are not these shards' records; merge into a new --out",
                existing.display(),
                old.len()
            )));
        }
    }
    write_records(&s.plan, &records, out)?;
    let summary = summarize(&s.plan, &records, grouping, &s.manifest, &|id| source.prompt(id), None);
    write_report(out, &summary)?;
    tracing::info!("merged {} shards ({} episodes) into {}", shards.len(), records.len(), out.display());
    Ok(Evaluated { summary, report: RunReport::default(), skipped: records.len() })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::plan::StepLimit;
    use crate::eval::record::{test_manifest, test_record};
    use data::analysis::stats::Outcome;

    fn plan() -> Plan {
        Plan::new(data::task_set::parse_task_set("core:1,4").unwrap(), vec![0, 1], 3, StepLimit::Fixed(350)).unwrap()
    }

    #[test]
    fn shards_parse_and_partition_the_plan() {
        assert_eq!(Shard::parse("2/3").unwrap(), Shard { index: 2, count: 3 });
        for bad in ["0/2", "3/2", "1/0", "1", "a/b", "1/2/3"] {
            assert!(Shard::parse(bad).is_err(), "{bad}");
        }
        let p = plan();
        let parts: Vec<Plan> = (1..=3).map(|i| Shard { index: i, count: 3 }.select(p.clone())).collect();
        let mut keys: Vec<EpisodeKey> = parts.iter().flat_map(|q| q.jobs.iter().map(|j| q.key(j))).collect();
        assert_eq!(keys.len(), p.jobs.len());
        keys.sort();
        let mut all: Vec<EpisodeKey> = p.jobs.iter().map(|j| p.key(j)).collect();
        all.sort();
        assert_eq!(keys, all, "each episode in exactly one shard");
        // Every shard gets a share of each task.
        for q in &parts {
            assert!(q.jobs.iter().any(|j| j.task == 0) && q.jobs.iter().any(|j| j.task == 1));
        }
    }

    fn write_shard(dir: &Path, p: &Plan, shard: Shard, skip_last: bool) {
        std::fs::create_dir_all(dir).unwrap();
        let m = Manifest { shard: Some(shard.to_string()), ..test_manifest("zero") };
        m.write_or_check(&dir.join("eval_config.json")).unwrap();
        let q = shard.select(p.clone());
        let n = q.jobs.len() - usize::from(skip_last);
        let mut text = String::new();
        for j in &q.jobs[..n] {
            let o = if j.episode % 2 == 0 { Outcome::Success } else { Outcome::ApproachFailed };
            text.push_str(&serde_json::to_string(&test_record(&q, j, Some(o))).unwrap());
            text.push('\n');
        }
        std::fs::write(dir.join("episodes.jsonl"), text).unwrap();
    }

    #[test]
    fn shards_are_checked_before_they_merge() {
        let d = tempfile::tempdir().unwrap();
        let p = plan();
        let unsharded = test_manifest("zero");
        let (a, b) = (d.path().join("a"), d.path().join("b"));
        write_shard(&a, &p, Shard { index: 1, count: 2 }, false);
        write_shard(&b, &p, Shard { index: 2, count: 2 }, false);
        let read = |dirs: &[&Path]| dirs.iter().map(|x| read_shard(x, &unsharded)).collect::<Result<Vec<_>>>();
        let both = read(&[&a, &b]).unwrap();
        check_cover(&both).unwrap();
        let merged = collect(&p, &both).unwrap();
        assert_eq!(merged.len(), p.jobs.len());
        // Only one of the two, or one twice.
        assert!(check_cover(&read(&[&a]).unwrap()).unwrap_err().to_string().contains("shard 2/2 not given"));
        assert!(check_cover(&read(&[&a, &a]).unwrap()).unwrap_err().to_string().contains("are both shard 1/2"));
        // Another protocol.
        let other = Manifest { step_limit: "220".into(), ..unsharded.clone() };
        assert!(read_shard(&a, &other).err().unwrap().to_string().contains("step_limit"));
        // An unfinished shard.
        let c = d.path().join("c");
        write_shard(&c, &p, Shard { index: 2, count: 2 }, true);
        let e = collect(&p, &read(&[&a, &c]).unwrap()).unwrap_err().to_string();
        assert!(e.contains("has 5 of its 6 episodes"), "{e}");
        // A shard directory holding another shard's episode.
        let wrong = d.path().join("wrong");
        write_shard(&wrong, &p, Shard { index: 1, count: 2 }, false);
        let m = Manifest { shard: Some("2/2".into()), ..test_manifest("zero") };
        std::fs::write(wrong.join("eval_config.json"), serde_json::to_vec(&m).unwrap()).unwrap();
        let e = collect(&p, &read(&[&a, &wrong]).unwrap()).unwrap_err().to_string();
        assert!(e.contains("not one of its episodes"), "{e}");
        // Not a shard at all.
        let plain = d.path().join("plain");
        std::fs::create_dir_all(&plain).unwrap();
        unsharded.write_or_check(&plain.join("eval_config.json")).unwrap();
        assert!(read_shard(&plain, &unsharded).err().unwrap().to_string().contains("not a shard"));
    }
}
