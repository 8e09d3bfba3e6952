//! `vla eval` in the real simulator with the two reference policies: the scripted experts succeed
//! and pass through the approach phase before grasping; zero actions fail in the approach phase;
//! a rerun on the same output directory runs nothing new. Tests in this file share a lock so at
//! most two simulator workers run at once.
mod common;
use common::venv;
use std::path::Path;
use std::process::Output;
use std::sync::Mutex;

static SIM: Mutex<()> = Mutex::new(());

fn vla(args: &[&str], out: &Path) -> Output {
    venv::command(env!("CARGO_BIN_EXE_vla"))
        .arg("eval")
        .args(args)
        .arg("--out")
        .arg(out)
        .output()
        .expect("running vla eval")
}

fn text(o: &Output) -> String {
    format!("{}\n{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr))
}

fn json(p: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))).unwrap()
}

fn lines(p: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(p).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect()
}

#[test]
#[ignore = "needs scripts/setup.sh (LIBERO venv)"]
fn experts_succeed_through_the_eval_path_and_reach_the_approach_before_grasping() {
    let _g = SIM.lock().unwrap_or_else(|e| e.into_inner());
    let d = tempfile::tempdir().unwrap();
    let o = vla(
        &[
            "--policy",
            "expert",
            "--tasks",
            "core:1,4",
            "--episodes",
            "2",
            "--seeds",
            "0",
            "--workers",
            "2",
            "--fast-render",
            "--image-size",
            "64",
        ],
        d.path(),
    );
    assert!(o.status.success(), "{}", text(&o));
    let recs = lines(&d.path().join("episodes.jsonl"));
    assert_eq!(recs.len(), 4);
    for r in &recs {
        assert_eq!(r["success"], true, "{r}");
        assert_eq!(r["outcome"], "success", "{r}");
        let a = r["approach_step"].as_u64().unwrap_or_else(|| panic!("approach never reached: {r}"));
        let g = r["grasp_step"].as_u64().unwrap_or_else(|| panic!("no grasp: {r}"));
        assert!(a <= g, "approach at {a} after the grasp at {g}: {r}");
        assert!(r["steps"].as_u64().unwrap() > 50);
    }
    let s = json(&d.path().join("eval.json"));
    assert_eq!((s["planned"].as_u64(), s["ran"].as_u64(), s["failed"].as_u64()), (Some(4), Some(4), Some(0)));
    for t in s["tasks"].as_array().unwrap() {
        assert_eq!(t["success_rate"], 1.0, "{t}");
        assert_eq!(t["counts"]["n_succ"], 2);
    }
    assert!(d.path().join("success.png").is_file() && d.path().join("eval.md").is_file());
    assert!(text(&o).contains("| T4 |"), "{}", text(&o));
}

#[test]
#[ignore = "needs scripts/setup.sh (LIBERO venv)"]
fn zero_actions_fail_in_the_approach_phase_and_a_rerun_runs_nothing_new() {
    let _g = SIM.lock().unwrap_or_else(|e| e.into_inner());
    let d = tempfile::tempdir().unwrap();
    let args = [
        "--policy",
        "zero",
        "--tasks",
        "core:8",
        "--episodes",
        "1",
        "--seeds",
        "3",
        "--workers",
        "1",
        "--max-steps",
        "25",
        "--fast-render",
        "--image-size",
        "64",
        "--save-video",
        "1",
    ];
    let o = vla(&args, d.path());
    assert!(o.status.success(), "{}", text(&o));
    let recs = lines(&d.path().join("episodes.jsonl"));
    assert_eq!(recs.len(), 1);
    let r = &recs[0];
    assert_eq!(
        (r["success"].as_bool(), r["outcome"].as_str(), r["steps"].as_u64()),
        (Some(false), Some("approach_failed"), Some(25)),
        "{r}"
    );
    assert_eq!(r["init"].as_u64(), Some(train::eval::plan::init_permutation(3, 50)[0] as u64));
    let video = d.path().join(r["video"].as_str().expect("video recorded"));
    assert!(std::fs::metadata(&video).unwrap().len() > 1000, "{}", video.display());
    let s = json(&d.path().join("eval.json"));
    assert_eq!(s["tasks"][0]["p_appr"], 1.0);
    assert_eq!(s["tasks"][0]["group"], "tail");

    // Resume: the same command again runs no episode and leaves the log alone.
    let before = std::fs::read_to_string(d.path().join("episodes.jsonl")).unwrap();
    let o = vla(&args, d.path());
    assert!(o.status.success(), "{}", text(&o));
    assert!(text(&o).contains("no new episodes (1 already recorded"), "{}", text(&o));
    assert_eq!(std::fs::read_to_string(d.path().join("episodes.jsonl")).unwrap(), before);
    // Other settings on the same directory are refused, not mixed in.
    let mut other = args.to_vec();
    other[11] = "30";
    assert_eq!(other[10], "--max-steps");
    let o = vla(&other, d.path());
    assert!(!o.status.success() && text(&o).contains("step_limit"), "{}", text(&o));
}
