//! The evaluation records committed under `docs/results/` are the ones behind the figures the
//! documents print: every `episodes.jsonl.gz` there, recounted episode by episode, gives its
//! sibling `eval.json`'s per-task phase counts, and the per-episode claims of
//! `docs/results/perturbed/README.md` (how many failures end in the approach phase, per group)
//! are recomputed from the records and must appear in it word for word. No simulator needed: a
//! reader can check a result from the repository alone.

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};

use data::analysis::groups::Group;
use data::analysis::stats::{Outcome, PhaseCounts};
use train::eval::record::EpisodeRecord;
use train::eval::summary::EvalSummary;

fn results_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../docs/results")
}

/// Every `episodes.jsonl.gz` under `dir`.
fn gz_records(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display())) {
        let p = e.unwrap().path();
        if p.is_dir() {
            gz_records(&p, out);
        } else if p.file_name().is_some_and(|n| n == "episodes.jsonl.gz") {
            out.push(p);
        }
    }
}

fn read_records(p: &Path) -> Vec<EpisodeRecord> {
    let f = std::fs::File::open(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    BufReader::new(flate2::read::GzDecoder::new(f))
        .lines()
        .enumerate()
        .map(|(i, l)| {
            let l = l.unwrap_or_else(|e| panic!("{} line {}: {e}", p.display(), i + 1));
            serde_json::from_str(&l).unwrap_or_else(|e| panic!("{} line {}: {e}", p.display(), i + 1))
        })
        .collect()
}

fn read_summary(p: &Path) -> EvalSummary {
    let text = std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// The records of the episodes `s` planned (its seeds, episodes 0..episodes_per_seed), by task.
fn counts_by_task(s: &EvalSummary, recs: &[EpisodeRecord]) -> BTreeMap<String, PhaseCounts> {
    let mut out: BTreeMap<String, PhaseCounts> = BTreeMap::new();
    for r in recs.iter().filter(|r| s.seeds.contains(&r.seed) && r.episode < s.episodes_per_seed) {
        let c = out.entry(r.task.clone()).or_default();
        match r.outcome {
            Some(Outcome::Success) => c.n_succ += 1,
            Some(Outcome::ExecutionFailed) => c.n_exec += 1,
            Some(Outcome::ApproachFailed) => c.n_appr += 1,
            None => {}
        }
    }
    out
}

#[test]
fn committed_episode_records_give_their_eval_json_counts() {
    let mut files = Vec::new();
    gz_records(&results_dir(), &mut files);
    assert!(!files.is_empty(), "no episodes.jsonl.gz under {}", results_dir().display());
    for f in &files {
        let summary = read_summary(&f.with_file_name("eval.json"));
        let counts = counts_by_task(&summary, &read_records(f));
        for t in &summary.tasks {
            assert_eq!(counts.get(&t.task).copied().unwrap_or_default(), t.counts, "{}: {}", f.display(), t.task);
        }
        assert_eq!(counts.len(), summary.tasks.len(), "{}: records of tasks eval.json does not list", f.display());
    }
}

/// "`a` of its `f` failures end in the approach phase (head `ah` of `fh`, tail `at` of `ft`)",
/// recomputed from one evaluation's records.
fn approach_claim(dir: &Path) -> String {
    let s = read_summary(&dir.join("eval.json"));
    let counts = counts_by_task(&s, &read_records(&dir.join("episodes.jsonl.gz")));
    let group = |t: &str| s.tasks.iter().find(|x| x.task == t).map(|x| x.group).unwrap();
    let (mut all, mut head, mut tail) = ((0, 0), (0, 0), (0, 0));
    for (t, c) in &counts {
        let fails = (c.n_appr, c.n_appr + c.n_exec);
        for acc in [
            Some(&mut all),
            (group(t) == Group::Head).then_some(&mut head),
            (group(t) == Group::Tail).then_some(&mut tail),
        ]
        .into_iter()
        .flatten()
        {
            acc.0 += fails.0;
            acc.1 += fails.1;
        }
    }
    format!(
        "{} of its {} failures end in the approach phase (head {} of {}, tail {} of {})",
        all.0, all.1, head.0, head.1, tail.0, tail.1
    )
}

/// A document's text with every run of whitespace one space, so rewrapping keeps a claim.
fn one_line(text: &str) -> String {
    text.split_whitespace().collect::<Vec<_>>().join(" ")
}

#[test]
fn the_perturbed_readme_claims_follow_from_the_records() {
    let dir = results_dir().join("perturbed");
    let readme = one_line(&std::fs::read_to_string(dir.join("README.md")).unwrap());
    for run in ["core-full-swap", "core-full-swap20", "core-full-swap50", "core-full-x0.1", "core-full-y0.1"] {
        let claim = approach_claim(&dir.join(run));
        assert!(readme.contains(&claim), "docs/results/perturbed/README.md should say, for {run}: \"{claim}\"");
    }
}

/// docs/results.md: "FULL, LT and APA reach the primary object in 1,500 of 1,500 episodes": a
/// count claim, which their committed `eval.json`s (no episode records survived) still carry.
#[test]
fn no_approach_failure_in_the_three_one_draw_evaluations() {
    let (mut ran, mut appr) = (0, 0);
    for run in ["full", "lt", "apa"] {
        let s = read_summary(&results_dir().join("ltdata").join(run).join("eval.json"));
        ran += s.tasks.iter().map(|t| t.ran).sum::<usize>();
        appr += s.tasks.iter().map(|t| t.counts.n_appr).sum::<usize>();
    }
    assert_eq!((ran - appr, ran), (1500, 1500));
    let doc = one_line(&std::fs::read_to_string(results_dir().join("../results.md")).unwrap());
    assert!(doc.contains("FULL, LT and APA reach the primary object in 1,500 of 1,500 episodes"));
}
