//! Episodes that cannot run are recorded as errors, the evaluation goes on, and `eval.json` counts
//! them: a policy that asks the simulator for an object the scene does not have, and a simulator
//! worker killed in the middle of an episode (replaced by a fresh one). Tests share a lock so at
//! most one simulator worker runs per test at a time.
//!
//! The kill waits on events, not on time: the policy of the victim episode reports that it runs
//! and holds its first step until the test has killed the worker under it and seen it dead.
mod common;
use common::venv;
use data::analysis::groups::Grouping;
use data::analysis::phases::ApproachRule;
use sim::{Env, Observation};
use std::path::{Path, PathBuf};
use std::sync::{mpsc, Mutex};
use std::time::Duration;
use train::eval::plan::{Plan, StepLimit};
use train::eval::policy::{EpisodePolicy, PolicySource, ZERO_ACTION};
use train::eval::record::Manifest;
use train::eval::runner::RunOptions;
use train::eval::{evaluate, EvalSettings};

static SIM: Mutex<()> = Mutex::new(());

/// The `vla` binary (it serves the simulator workers); checks first that the venv is there.
fn vla_exe() -> PathBuf {
    venv::require();
    PathBuf::from(env!("CARGO_BIN_EXE_vla"))
}

/// One worker, 64 px fast render, `episodes` episodes of seed 0 with at most `max_steps` steps
/// of `tasks`, written to `out`, recorded under what `vla eval --policy <policy> ...` records.
fn settings(out: &Path, policy: &str, tasks: &str, episodes: usize, max_steps: usize) -> EvalSettings {
    let tasks = data::task_set::parse_task_set(tasks).unwrap();
    let plan = Plan::new(tasks, vec![0], episodes, StepLimit::Fixed(max_steps)).unwrap();
    let env = sim::EnvOptions { image_size: 64, fast_render: true, ..Default::default() };
    let manifest = Manifest {
        policy: policy.into(),
        checkpoint: None,
        instructions: None,
        step_limit: max_steps.to_string(),
        render_size: 64,
        fast_render: true,
        lean_render: false,
        sim_loop: Some(env.sim_loop.name().to_string()),
        settle_steps: env.settle_steps,
        approach_rule: ApproachRule::default(),
        action_execution: None,
        starts: None,
        weights_sha256: None,
        shard: None,
    };
    EvalSettings {
        plan,
        run: RunOptions {
            worker_exe: vla_exe(),
            workers: 1,
            env,
            rule: ApproachRule::default(),
            save_video: 0,
            out: out.to_path_buf(),
        },
        manifest,
        retry_errors: false,
    }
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
#[ignore = "needs scripts/setup.sh (LIBERO venv)"]
fn a_policy_error_is_recorded_and_the_evaluation_goes_on() {
    let _g = SIM.lock().unwrap_or_else(|e| e.into_inner());
    let d = tempfile::tempdir().unwrap();
    let settings = settings(d.path(), "misspelt-object", "core:4", 2, 5);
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

/// Pids of the direct children of this process whose command line has `sim-worker` (from /proc).
fn sim_workers() -> Vec<u32> {
    let me = std::process::id();
    let mut out = Vec::new();
    for e in std::fs::read_dir("/proc").into_iter().flatten().flatten() {
        let Some(pid) = e.file_name().to_str().and_then(|s| s.parse::<u32>().ok()) else { continue };
        let Ok(stat) = std::fs::read_to_string(e.path().join("stat")) else { continue };
        // Fields after the parenthesised command name: state, ppid, ...
        let ppid = stat
            .rsplit_once(')')
            .and_then(|(_, rest)| rest.split_whitespace().nth(1))
            .and_then(|p| p.parse::<u32>().ok());
        let cmdline = std::fs::read(e.path().join("cmdline")).unwrap_or_default();
        if ppid == Some(me) && cmdline.split(|&b| b == 0).any(|a| a == b"sim-worker") {
            out.push(pid);
        }
    }
    out
}

/// Whether `pid` has died: gone, or a zombie its parent (the runner) has not reaped yet.
fn dead(pid: u32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Ok(stat) => stat.rsplit_once(')').and_then(|(_, rest)| rest.split_whitespace().next()) == Some("Z"),
        Err(_) => true,
    }
}

/// Zero actions (recorded as the `zero` policy); the first step of episode `victim` reports on
/// `running` that the episode runs, then waits on `resume`.
struct HoldsOneEpisode {
    victim: usize,
    running: Mutex<mpsc::Sender<()>>,
    resume: Mutex<mpsc::Receiver<()>>,
}

struct Held<'a> {
    source: &'a HoldsOneEpisode,
    hold: bool,
}

impl EpisodePolicy for Held<'_> {
    fn act(&mut self, _env: &mut dyn Env, _obs: &Observation) -> train::eval::Result<[f32; 7]> {
        if std::mem::take(&mut self.hold) {
            let _ = self.source.running.lock().unwrap_or_else(|e| e.into_inner()).send(());
            let _ = self.source.resume.lock().unwrap_or_else(|e| e.into_inner()).recv();
        }
        Ok(ZERO_ACTION)
    }
}

impl PolicySource for HoldsOneEpisode {
    fn kind(&self) -> &str {
        "zero"
    }
    fn episode(
        &self,
        _task: &data::tasks::Task,
        _seed: u64,
        episode: usize,
    ) -> train::eval::Result<Box<dyn EpisodePolicy + '_>> {
        Ok(Box::new(Held { source: self, hold: episode == self.victim }))
    }
}

#[test]
#[ignore = "needs scripts/setup.sh (LIBERO venv)"]
fn a_killed_worker_is_recorded_replaced_and_counted() {
    let _g = SIM.lock().unwrap_or_else(|e| e.into_inner());
    let d = tempfile::tempdir().unwrap();
    let (running_tx, running) = mpsc::channel();
    let (resume, resume_rx) = mpsc::channel();
    let source = HoldsOneEpisode { victim: 1, running: Mutex::new(running_tx), resume: Mutex::new(resume_rx) };
    let settings = settings(d.path(), "zero", "core:1", 3, 20);
    let r = std::thread::scope(|s| {
        // Owned by this closure, so a failed assertion below drops it and releases the episode.
        let resume = resume;
        let eval = s.spawn(|| evaluate(&settings, &source, &Grouping::libero_core_lt()));
        // Episode 1 is at its first step: its scene is reset and the worker waits for the step.
        while running.recv_timeout(Duration::from_millis(200)).is_err() {
            assert!(!eval.is_finished(), "the evaluation ended before episode 1 started");
        }
        let workers = sim_workers();
        assert_eq!(workers.len(), 1, "expected one sim worker, found {workers:?}");
        let st = std::process::Command::new("kill").args(["-9", &workers[0].to_string()]).status().unwrap();
        assert!(st.success());
        while !dead(workers[0]) {
            std::thread::sleep(Duration::from_millis(10));
        }
        resume.send(()).unwrap();
        eval.join().expect("evaluation thread").expect("the evaluation itself must not fail")
    });
    let s = &r.summary;
    assert_eq!((s.planned, s.ran, s.failed, s.missing), (3, 2, 1, 0));
    assert_eq!((r.report.errors, r.report.worker_spawns), (1, 2), "the killed worker is replaced once");
    let log = d.path().join("episodes.jsonl");
    let recs: Vec<serde_json::Value> =
        std::fs::read_to_string(&log).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(recs.len(), 3);
    let errs: Vec<&serde_json::Value> = recs.iter().filter(|r| !r["error"].is_null()).collect();
    assert_eq!(errs.len(), 1, "{recs:?}");
    assert_eq!(errs[0]["episode"], 1, "{}", errs[0]);
    assert!(errs[0]["error"].as_str().unwrap().contains("sim worker"), "{}", errs[0]);
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.path().join("eval.json")).unwrap()).unwrap();
    assert_eq!((json["planned"].as_u64(), json["ran"].as_u64(), json["failed"].as_u64()), (Some(3), Some(2), Some(1)));
    assert_eq!(json["last_run"]["worker_spawns"], 2);
    // `vla eval` on the same directory (the same settings) runs nothing new, reports the episode
    // that did not run and exits non-zero.
    let out = venv::command(vla_exe())
        .args(["eval", "--policy", "zero", "--tasks", "core:1", "--episodes", "3", "--seeds", "0", "--workers", "1"])
        .args(["--max-steps", "20", "--fast-render", "--image-size", "64", "--out"])
        .arg(d.path())
        .output()
        .unwrap();
    let text = format!("{}\n{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert!(!out.status.success(), "an evaluation with an episode that did not run must exit non-zero: {text}");
    assert!(text.contains("no new episodes") && text.contains("1 of 3 planned episodes did not run"), "{text}");
}
