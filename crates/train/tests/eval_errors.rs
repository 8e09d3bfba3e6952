//! Episodes that cannot run are recorded as errors, the evaluation goes on, and `eval.json` counts
//! them: a policy that asks the simulator for an object the scene does not have, and a simulator
//! worker killed in the middle of an episode (replaced by a fresh one). Tests share a lock so at
//! most one simulator worker runs per test at a time.
use sim::{Env, Observation};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Mutex;
use std::time::{Duration, Instant};
use train::eval::groups::Grouping;
use train::eval::phases::ApproachRule;
use train::eval::plan::{Plan, StepLimit};
use train::eval::policy::{EpisodePolicy, PolicySource, ZERO_ACTION};
use train::eval::record::Manifest;
use train::eval::runner::RunOptions;
use train::eval::{evaluate, EvalSettings};

static SIM: Mutex<()> = Mutex::new(());

fn vla_exe() -> PathBuf {
    // $VLA_VENV, else the workspace's .venv (how the simulator itself finds it).
    let venv = std::env::var_os("VLA_VENV")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../../.venv"))
        .join("bin/python");
    assert!(
        venv.exists(),
        "{} is missing: run scripts/setup.sh to create the project's Python environment (or set VLA_VENV)",
        venv.display()
    );
    PathBuf::from(env!("CARGO_BIN_EXE_vla"))
}

/// Looks at the primary object through a misspelt name in episode 0, holds still otherwise.
struct MisspeltObject;

struct Episode(usize);

impl EpisodePolicy for Episode {
    fn act(&mut self, env: &mut dyn Env, _obs: &Observation) -> train::eval::Result<[f32; 7]> {
        if self.0 == 0 {
            env.object_pose("ketchup_one")?;
        }
        Ok(ZERO_ACTION)
    }
}

impl PolicySource for MisspeltObject {
    fn kind(&self) -> &str {
        "misspelt-object"
    }
    fn episode(
        &self,
        _task: &data::tasks::Task,
        _seed: u64,
        episode: usize,
    ) -> train::eval::Result<Box<dyn EpisodePolicy + '_>> {
        Ok(Box::new(Episode(episode)))
    }
}

#[test]
fn a_policy_error_is_recorded_and_the_evaluation_goes_on() {
    let _g = SIM.lock().unwrap_or_else(|e| e.into_inner());
    let d = tempfile::tempdir().unwrap();
    let tasks = data::task_set::parse_task_set("core:4").unwrap();
    let plan = Plan::new(tasks, vec![0], 2, StepLimit::Fixed(5)).unwrap();
    let env = sim::EnvOptions { image_size: 64, fast_render: true, ..Default::default() };
    let manifest = Manifest {
        policy: "misspelt-object".into(),
        checkpoint: None,
        instructions: None,
        step_limit: "5".into(),
        render_size: 64,
        fast_render: true,
        settle_steps: env.settle_steps,
        approach_rule: ApproachRule::default(),
        action_execution: None,
        starts: None,
    };
    let settings = EvalSettings {
        plan,
        run: RunOptions {
            worker_exe: vla_exe(),
            workers: 1,
            env,
            rule: ApproachRule::default(),
            save_video: 0,
            out: d.path().to_path_buf(),
        },
        manifest,
        retry_errors: false,
    };
    let r =
        evaluate(&settings, &MisspeltObject, &Grouping::libero_core_lt()).expect("the evaluation itself must not fail");
    let s = &r.summary;
    assert_eq!((s.planned, s.ran, s.failed, s.missing), (2, 1, 1, 0));
    assert_eq!(r.report.errors, 1);
    // LIBERO rejected the name (a KeyError, an invalid request): the worker stays in place.
    assert_eq!(r.report.worker_spawns, 1);
    let log = std::fs::read_to_string(d.path().join("episodes.jsonl")).unwrap();
    let first: serde_json::Value =
        serde_json::from_str(log.lines().find(|l| l.contains("\"episode\":0")).unwrap()).unwrap();
    let err = first["error"].as_str().expect("error recorded");
    assert!(err.contains("ketchup_one"), "{err}");
    assert!(first["outcome"].is_null());
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.path().join("eval.json")).unwrap()).unwrap();
    assert_eq!(json["failed"], 1);
    assert_eq!(json["tasks"][0]["failed"], 1);
    assert!(s.to_markdown().contains("1 failed to run"));
}

/// Pids of the direct children of `parent` (from /proc).
fn children(parent: u32) -> Vec<u32> {
    let mut out = Vec::new();
    for e in std::fs::read_dir("/proc").into_iter().flatten().flatten() {
        let Some(pid) = e.file_name().to_str().and_then(|s| s.parse::<u32>().ok()) else { continue };
        let Ok(stat) = std::fs::read_to_string(e.path().join("stat")) else { continue };
        // Fields after the parenthesised command name: state, ppid, ...
        let ppid = stat
            .rsplit_once(')')
            .and_then(|(_, rest)| rest.split_whitespace().nth(1))
            .and_then(|p| p.parse::<u32>().ok());
        if ppid == Some(parent) {
            out.push(pid);
        }
    }
    out
}

#[test]
fn a_killed_worker_is_recorded_replaced_and_counted() {
    let _g = SIM.lock().unwrap_or_else(|e| e.into_inner());
    let d = tempfile::tempdir().unwrap();
    let mut child = Command::new(vla_exe())
        .args([
            "eval",
            "--policy",
            "zero",
            "--tasks",
            "core:1",
            "--episodes",
            "3",
            "--seeds",
            "0",
            "--workers",
            "1",
            "--max-steps",
            "80",
            "--fast-render",
            "--image-size",
            "64",
            "--out",
        ])
        .arg(d.path())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let log = d.path().join("episodes.jsonl");
    let t = Instant::now();
    while std::fs::read_to_string(&log).map(|s| s.lines().count()).unwrap_or(0) < 1 {
        assert!(t.elapsed() < Duration::from_secs(300), "no episode after 300 s");
        assert!(child.try_wait().unwrap().is_none(), "vla eval exited early");
        std::thread::sleep(Duration::from_millis(100));
    }
    // Episode 2 is running now: kill the simulator worker under it.
    let workers = children(child.id());
    assert_eq!(workers.len(), 1, "expected one sim worker, found {workers:?}");
    let st = Command::new("kill").args(["-9", &workers[0].to_string()]).status().unwrap();
    assert!(st.success());
    let out = child.wait_with_output().unwrap();
    let text = format!("{}\n{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert!(!out.status.success(), "an evaluation with an episode that did not run must exit non-zero: {text}");
    assert!(text.contains("1 of 3 planned episodes did not run"), "{text}");
    let recs: Vec<serde_json::Value> =
        std::fs::read_to_string(&log).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(recs.len(), 3);
    let errs: Vec<&serde_json::Value> = recs.iter().filter(|r| !r["error"].is_null()).collect();
    assert_eq!(errs.len(), 1, "{recs:?}");
    assert!(errs[0]["error"].as_str().unwrap().contains("sim worker"), "{}", errs[0]);
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.path().join("eval.json")).unwrap()).unwrap();
    assert_eq!((s["planned"].as_u64(), s["ran"].as_u64(), s["failed"].as_u64()), (Some(3), Some(2), Some(1)));
    assert_eq!(s["last_run"]["worker_spawns"], 2);
}
