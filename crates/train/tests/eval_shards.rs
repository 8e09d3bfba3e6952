//! `vla eval --shard i/N` and `--merge` in the real simulator: the scripted experts on two Core
//! tasks, two episodes each, evaluated once whole and once as two shards that are then merged.
//! The merge must be the unsharded evaluation: the same episode records (apart from the
//! wall-clock fields, which differ between any two runs) and the same eval.json figures.
mod common;
use common::{text, venv};
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::Path;
use std::process::Output;

/// The protocol every run below shares: short expert episodes, one worker, a small render.
const PROTOCOL: [&str; 14] = [
    "--policy",
    "expert",
    "--tasks",
    "core:1,4",
    "--episodes",
    "2",
    "--seeds",
    "0",
    "--max-steps",
    "40",
    "--workers",
    "1",
    "--image-size",
    "64",
];

fn eval(extra: &[&str], out: &Path) -> Output {
    venv::command(env!("CARGO_BIN_EXE_vla"))
        .arg("eval")
        .args(PROTOCOL)
        .arg("--fast-render")
        .args(extra)
        .arg("--out")
        .arg(out)
        .output()
        .expect("running vla eval")
}

/// The fields of a record that describe where and how fast it ran, not what happened.
const CLOCK_FIELDS: [&str; 5] = ["wall_s", "policy_s", "env_s", "worker", "video"];

/// `episodes.jsonl` by (task, seed, episode), without the clock fields.
fn records(dir: &Path) -> BTreeMap<(String, u64, u64), Value> {
    let text = std::fs::read_to_string(dir.join("episodes.jsonl")).unwrap();
    text.lines()
        .map(|l| {
            let mut v: Value = serde_json::from_str(l).unwrap();
            let key =
                (v["task"].as_str().unwrap().to_string(), v["seed"].as_u64().unwrap(), v["episode"].as_u64().unwrap());
            for f in CLOCK_FIELDS {
                v.as_object_mut().unwrap().remove(f);
            }
            (key, v)
        })
        .collect()
}

/// `eval.json` without what depends on the clock (timing) or on one invocation (last_run).
fn summary(dir: &Path) -> Value {
    let mut v: Value = serde_json::from_str(&std::fs::read_to_string(dir.join("eval.json")).unwrap()).unwrap();
    let o = v.as_object_mut().unwrap();
    o.remove("timing");
    o.remove("last_run");
    v
}

#[test]
#[ignore = "needs scripts/setup.sh (LIBERO venv)"]
fn two_merged_shards_are_the_unsharded_evaluation() {
    let d = tempfile::tempdir().unwrap();
    let whole = d.path().join("whole");
    let o = eval(&[], &whole);
    assert!(o.status.success(), "{}", text(&o));

    let (s1, s2) = (d.path().join("shard1"), d.path().join("shard2"));
    for (s, dir) in [("1/2", &s1), ("2/2", &s2)] {
        let o = eval(&["--shard", s], dir);
        assert!(o.status.success(), "shard {s}: {}", text(&o));
        let cfg: Value = serde_json::from_str(&std::fs::read_to_string(dir.join("eval_config.json")).unwrap()).unwrap();
        assert_eq!(cfg["shard"], s);
        assert_eq!(records(dir).len(), 2, "shard {s} runs half of the 4 episodes");
    }
    // Each task in both shards: every 2nd episode of the task-major plan.
    let k1: Vec<_> = records(&s1).into_keys().collect();
    assert!(k1.iter().all(|k| k.2 == 0), "{k1:?}");

    // One shard alone does not merge, and leaves no output behind.
    let partial = d.path().join("partial");
    let o = eval(&["--merge", s1.to_str().unwrap()], &partial);
    assert!(!o.status.success() && text(&o).contains("shard 2/2 not given"), "{}", text(&o));
    assert!(!partial.join("eval.json").exists());

    let merged = d.path().join("merged");
    let both = format!("{},{}", s1.display(), s2.display());
    let o = eval(&["--merge", &both], &merged);
    assert!(o.status.success(), "{}", text(&o));
    assert_eq!(records(&merged), records(&whole), "the same episodes, with the same outcomes");
    assert_eq!(summary(&merged), summary(&whole), "the same report");
    let cfg: Value = serde_json::from_str(&std::fs::read_to_string(merged.join("eval_config.json")).unwrap()).unwrap();
    assert!(cfg.get("shard").is_none(), "the merge is the whole evaluation: {cfg}");

    // A merge run again agrees with itself; a whole `vla eval` on it finds nothing to run.
    let o = eval(&["--merge", &both], &merged);
    assert!(o.status.success(), "{}", text(&o));
    let o = eval(&[], &merged);
    assert!(o.status.success() && text(&o).contains("no new episodes (4 already recorded"), "{}", text(&o));
    assert_eq!(summary(&merged), summary(&whole));
}
