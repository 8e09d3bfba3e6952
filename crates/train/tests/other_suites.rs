//! The suites registered beyond LIBERO-Core and the pretraining set (libero_10, libero_90) work
//! where official files would be used: `vla eval` rolls out a libero_10 and a libero_90 task in
//! the real simulator (official init states, the suite's own step limit with `--max-steps
//! libero` unless capped), and `vla datagen` refuses them up front, naming the task, because no
//! scripted expert exists for them. The libero_goal tasks outside Core do have experts (they are
//! part of the pretraining set): datagen records one.
mod common;
use common::{datagen_args, text, venv};
use std::process::Output;

fn vla(args: &[&str]) -> Output {
    venv::command(env!("CARGO_BIN_EXE_vla")).args(args).output().expect("running vla")
}

const L10: &str = "libero_10/KITCHEN_SCENE3_turn_on_the_stove_and_put_the_moka_pot_on_it";
const L90: &str = "libero_90/KITCHEN_SCENE10_close_the_top_drawer_of_the_cabinet";

#[test]
#[ignore = "needs scripts/setup.sh (LIBERO venv)"]
fn libero_10_and_libero_90_tasks_evaluate_in_the_simulator() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("eval");
    let tasks = format!("{L10},{L90}");
    let o = vla(&[
        "eval",
        "--policy",
        "zero",
        "--tasks",
        &tasks,
        "--episodes",
        "1",
        "--seeds",
        "0",
        "--max-steps",
        "4",
        "--workers",
        "1",
        "--fast-render",
        "--out",
        &out.display().to_string(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("eval.json")).unwrap()).unwrap();
    let s = json.to_string();
    for t in [
        "KITCHEN_SCENE3_turn_on_the_stove_and_put_the_moka_pot_on_it",
        "KITCHEN_SCENE10_close_the_top_drawer_of_the_cabinet",
    ] {
        assert!(s.contains(t), "eval.json misses {t}: {s}");
    }
    let episodes = std::fs::read_to_string(out.join("episodes.jsonl")).unwrap();
    let lines: Vec<serde_json::Value> = episodes.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(lines.len(), 2, "{episodes}");
    for e in &lines {
        assert_eq!(e["success"], serde_json::Value::Bool(false), "the zero policy cannot succeed in 4 steps: {e}");
        assert_eq!(e["steps"], serde_json::json!(4), "{e}");
        assert!(e["approach_closest_m"].as_f64().is_some_and(|m| m > 0.0), "the primary object is found: {e}");
    }
}

#[test]
#[ignore = "needs scripts/setup.sh (LIBERO venv)"]
fn datagen_refuses_a_registered_task_without_a_scripted_expert() {
    let d = tempfile::tempdir().unwrap();
    for task in [L10, L90] {
        let o = vla(&[&datagen_args(task, "1")[..], &["--out", &d.path().join("data").display().to_string()]].concat());
        assert!(!o.status.success(), "{task}: datagen should fail");
        let t = text(&o);
        assert!(t.contains("no scripted expert") && t.contains(task), "{task}: {t}");
    }
}

#[test]
#[ignore = "needs scripts/setup.sh (LIBERO venv)"]
fn datagen_records_a_libero_goal_pretraining_task() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("data");
    let task = "libero_goal/turn_on_the_stove";
    let o = vla(&[&datagen_args(task, "1")[..], &["--no-wrist", "--out", &out.display().to_string()]].concat());
    assert!(o.status.success(), "{}", text(&o));
    let file = out.join("turn_on_the_stove_demo.hdf5");
    let r = data::format::DatasetReader::open(&file).unwrap_or_else(|e| panic!("{}: {e}", file.display()));
    assert_eq!(r.num_demos(), 1, "{}", text(&o));
}
