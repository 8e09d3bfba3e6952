//! `vla campaign run` end to end. Without the simulator: a campaign file is checked before any
//! step runs (an unknown key, a condition on other data than its datagen), and `--dry-run`
//! prints the plan and the estimate and runs nothing. In the real simulator, and on a local
//! one-node Ray cluster (scripts/setup_ray.sh's venv): a tiny campaign (two Core tasks, two
//! demos, 20 training steps, one evaluation in two shards merged, the report) run here step by
//! step and again through Ray, in two directories, leaves the same files; a rerun skips every
//! complete step. Without the simulator too: a condition restored from committed records
//! (`--set condition.lt.from_records=rec`) has every step done, copies its record in (never over
//! an evaluation there), starts the timings log with the record's lines; a missing one is named.
mod common;
use common::{text, venv};
use std::collections::BTreeSet;
use std::path::Path;
use std::process::Output;

fn vla(dir: &Path, args: &[&str]) -> Output {
    venv::command(env!("CARGO_BIN_EXE_vla")).current_dir(dir).args(args).output().expect("running vla")
}

/// A tiny campaign: its config and campaign files in `dir`, every path relative to it.
fn tiny(dir: &Path, extra: &str) {
    let cfg = "[model]\npreset = \"tiny\"\n[data]\nroot = \"data/tiny\"\ntasks = \"core:1,4\"\ncounts = \"1,1\"\n\
               [train]\nout = \"runs/tiny\"\nsteps = 20\nbatch_size = 16\nlog_every = 5\ncheckpoint_every = 10\n\
               [optim]\nwarmup_steps = 5\n";
    std::fs::write(dir.join("tiny.toml"), cfg).unwrap();
    let campaign = format!(
        r#"[campaign]
state = "runs/campaign"
[[datagen]]
name = "tiny"
tasks = "core:1,4"
counts = "1,1"
out = "data/tiny"
args = ["--workers", "1", "--fast-render", "--image-size", "64", "--seed", "5"]
minutes = 1
[[condition]]
name = "lt"
config = "tiny.toml"
data = "tiny"
cpus = 1
minutes = 0.5
[[evaluation]]
name = "core"
tasks = "core:1,4"
episodes = 1
seeds = "0"
max_steps = 10
args = ["--workers", "1", "--fast-render"]
shards = 2
minutes = 1
[report]
out = "results"
{extra}"#
    );
    std::fs::write(dir.join("campaign.toml"), campaign).unwrap();
}

#[test]
fn a_bad_campaign_file_is_refused_before_any_step() {
    let d = tempfile::tempdir().unwrap();
    tiny(d.path(), "colour = \"red\"\n");
    let o = vla(d.path(), &["campaign", "run", "campaign.toml"]);
    assert!(!o.status.success());
    assert!(text(&o).contains("campaign.toml") && text(&o).contains("unknown field `colour`"), "{}", text(&o));
    tiny(d.path(), "");
    let cfg = std::fs::read_to_string(d.path().join("tiny.toml")).unwrap().replace("data/tiny", "data/other");
    std::fs::write(d.path().join("tiny.toml"), cfg).unwrap();
    let o = vla(d.path(), &["campaign", "run", "campaign.toml"]);
    assert!(!o.status.success());
    assert!(text(&o).contains("trains on data.root = data/other"), "{}", text(&o));
    assert!(!d.path().join("runs").exists() && !d.path().join("data").exists(), "a refused campaign wrote something");
}

#[test]
fn a_dry_run_prints_the_plan_and_the_estimate_and_runs_nothing() {
    let d = tempfile::tempdir().unwrap();
    tiny(d.path(), "");
    let o = vla(d.path(), &["campaign", "run", "campaign.toml", "--dry-run"]);
    assert!(o.status.success(), "{}", text(&o));
    let out = String::from_utf8_lossy(&o.stdout).to_string();
    println!("{out}");
    let lines: Vec<&str> = out.lines().collect();
    let names: Vec<&str> = lines.iter().filter_map(|l| l.split_whitespace().nth(1)).collect();
    assert_eq!(names[..6], ["datagen:tiny", "train:lt", "eval:lt#1/2", "eval:lt#2/2", "eval:lt", "report"]);
    assert!(lines[2].contains("vla eval --checkpoint runs/tiny/last --out runs/tiny/eval-shard1of2"), "{out}");
    assert!(lines[2].ends_with("--shard 1/2"), "{out}");
    assert!(out.contains("0 of 6 steps done; left: 0:03 h:mm of wall time"), "{out}");
    assert!(!d.path().join("runs").exists(), "a dry run wrote something");
}

/// Every file under `dir` (relative), without the driver's own (the plan it was handed).
fn files(dir: &Path) -> BTreeSet<String> {
    let mut out = BTreeSet::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.insert(p.strip_prefix(dir).unwrap().display().to_string());
            }
        }
    }
    out.retain(|f| !f.ends_with("plan.json") && !f.ends_with("ray_campaign.py"));
    out
}

/// Step names with a `done` line in the campaign's timings log, and whether every line names
/// its machine.
fn done_steps(dir: &Path) -> (BTreeSet<String>, bool) {
    let log = std::fs::read_to_string(dir.join("runs/campaign/timings.jsonl")).unwrap();
    let recs: Vec<serde_json::Value> = log.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    let named = recs.iter().all(|r| r["machine"].as_str().is_some_and(|m| m.contains(" CPUs, ")));
    (recs.iter().filter(|r| r["status"] == "done").map(|r| r["step"].as_str().unwrap().to_string()).collect(), named)
}

#[test]
#[ignore = "needs scripts/setup.sh (LIBERO venv) and scripts/setup_ray.sh (Ray venv)"]
fn a_tiny_campaign_leaves_the_same_files_here_and_on_a_local_ray_cluster() {
    let (here, on_ray) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    tiny(here.path(), "");
    tiny(on_ray.path(), "");
    let o = vla(here.path(), &["campaign", "run", "campaign.toml"]);
    assert!(o.status.success(), "local run: {}", text(&o));
    println!("{}", String::from_utf8_lossy(&o.stdout));

    let ray_tmp = tempfile::Builder::new().prefix("ray").tempdir_in("/tmp").unwrap();
    let o = venv::command(env!("CARGO_BIN_EXE_vla"))
        .current_dir(on_ray.path())
        .env("VLA_RAY_TEMP_DIR", ray_tmp.path())
        .args(["campaign", "run", "campaign.toml", "--ray", "local"])
        .output()
        .expect("running vla campaign --ray");
    assert!(o.status.success(), "Ray run: {}", text(&o));
    let out = text(&o);
    println!("{out}");
    assert!(out.contains("[ray] all 6 steps finished"), "{out}");

    let (a, b) = (files(here.path()), files(on_ray.path()));
    assert_eq!(a, b, "the local and the Ray run left different files");
    for f in [
        "data/tiny/datagen-last-run.json",
        "runs/tiny/last",
        "runs/tiny/eval/eval.json",
        "runs/tiny/eval-shard2of2/eval.json",
    ] {
        assert!(a.contains(f), "no {f}: {a:?}");
    }
    for dir in [here.path(), on_ray.path()] {
        let (done, named) = done_steps(dir);
        let want: BTreeSet<String> =
            ["datagen:tiny", "train:lt", "eval:lt#1/2", "eval:lt#2/2", "eval:lt", "report"].map(String::from).into();
        assert_eq!(done, want, "{}", dir.display());
        assert!(named, "a timings line without its machine");
        let eval: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join("runs/tiny/eval/eval.json")).unwrap()).unwrap();
        assert_eq!((eval["planned"].as_u64(), eval["ran"].as_u64()), (Some(2), Some(2)), "{eval}");
    }

    // A rerun skips every complete step (the report always runs).
    let o = vla(here.path(), &["campaign", "run", "campaign.toml"]);
    assert!(o.status.success(), "rerun: {}", text(&o));
    let out = String::from_utf8_lossy(&o.stdout).to_string();
    assert_eq!(out.lines().filter(|l| l.starts_with("skip  ")).count(), 5, "{out}");
    assert!(out.contains("campaign complete: 1 steps run, 5 complete already"), "{out}");
}

#[test]
fn a_restored_run_is_done_from_its_record_and_a_missing_record_is_named() {
    let d = tempfile::tempdir().unwrap();
    tiny(d.path(), "");
    // The same campaign without its report (which would read the record as a real evaluation).
    let file = std::fs::read_to_string(d.path().join("campaign.toml")).unwrap();
    std::fs::write(d.path().join("campaign.toml"), &file[..file.find("[report]").unwrap()]).unwrap();
    let set = ["--set", "condition.lt.from_records=rec"];
    let o = vla(d.path(), &[&["campaign", "run", "campaign.toml", "--dry-run"][..], &set].concat());
    assert!(!o.status.success(), "a missing record must be refused");
    assert!(text_has(&o, "condition \"lt\"") && text_has(&o, "no record rec/lt/eval.json"), "{}", text(&o));

    std::fs::create_dir_all(d.path().join("rec/lt")).unwrap();
    std::fs::write(d.path().join("rec/lt/eval.json"), "{\"record\": 1}").unwrap();
    std::fs::write(
        d.path().join("rec/timings.jsonl"),
        "{\"step\":\"train:lt\",\"status\":\"done\",\"wall_s\":60,\"started\":\"a\",\"finished\":\"b\"}\n\
         {\"step\":\"compare:lt\",\"status\":\"done\",\"wall_s\":1,\"started\":\"a\",\"finished\":\"b\"}\n",
    )
    .unwrap();
    let o = vla(d.path(), &[&["campaign", "run", "campaign.toml", "--dry-run"][..], &set].concat());
    assert!(o.status.success(), "{}", text(&o));
    let out = String::from_utf8_lossy(&o.stdout).to_string();
    println!("{out}");
    assert_eq!(out.matches("(restored from rec)").count(), 5, "datagen, train and the three eval steps: {out}");
    assert!(out.contains("5 of 5 steps done"), "{out}");
    assert!(!d.path().join("runs").exists(), "a dry run wrote something");

    let o = vla(d.path(), &[&["campaign", "run", "campaign.toml"][..], &set].concat());
    assert!(o.status.success(), "{}", text(&o));
    let out = String::from_utf8_lossy(&o.stdout).to_string();
    assert!(
        out.contains("skip  train:lt (restored from rec)") && out.contains("campaign complete: 0 steps run"),
        "{out}"
    );
    let eval = d.path().join("runs/tiny/eval/eval.json");
    assert_eq!(std::fs::read_to_string(&eval).unwrap(), "{\"record\": 1}");
    let log = std::fs::read_to_string(d.path().join("runs/campaign/timings.jsonl")).unwrap();
    assert!(
        log.contains("\"step\":\"train:lt\"") && !log.contains("compare:lt"),
        "the restored steps' lines only: {log}"
    );
    assert!(!d.path().join("data").exists(), "the datagen only the restored run needed ran");
    // An evaluation already there is never overwritten.
    std::fs::write(&eval, "mine").unwrap();
    let o = vla(d.path(), &[&["campaign", "run", "campaign.toml"][..], &set].concat());
    assert!(o.status.success() && text_has(&o, "keep"), "{}", text(&o));
    assert_eq!(std::fs::read_to_string(&eval).unwrap(), "mine");
}

fn text_has(o: &Output, s: &str) -> bool {
    text(o).contains(s)
}
