//! The policy outside Rust is the same policy: LIBERO's own Python loop (`OffScreenRenderEnv`,
//! python/tests/libero_loop.py, not our bridge) drives `models/core-full` through the installed
//! `vla_lt` wheel, and through `vla serve` with openpi's `openpi-client` from PyPI, on official
//! init states of two Core tasks (T3, T7) under the render mode `vla eval` uses for that
//! checkpoint (its `[eval]`: fast render, 128 px). Each must execute the same actions, step by
//! step, and reach the same outcome as `vla eval` (whose per-step actions come from its
//! `train::eval::rollout` debug log) on those init states.
//!
//! Also here: the server's answers to bad input (a wrong image shape, a missing key, a NaN state,
//! a client that disconnects mid-request, a full queue) each reach that client as a message
//! while the server keeps serving the others; and the wheel's dataset side (a LIBERO HDF5 demo
//! into numpy, the task registry) and its Python exceptions.
//!
//! The wheel is what `scripts/setup.sh` built and installed; after changing the Rust code, run
//! it again (it rebuilds and reinstalls the wheel) before these tests.
mod common;
use common::venv;
use std::collections::BTreeMap;
use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::OnceLock;

const TASKS: &str = "core:3,7";
const EPISODES: usize = 2;

fn vla_exe() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_vla"))
}

fn root() -> PathBuf {
    venv::workspace_root()
}

fn policy_dir() -> PathBuf {
    root().join("models/core-full")
}

fn script(name: &str) -> PathBuf {
    root().join("python/tests").join(name)
}

/// One episode: its start, outcome and executed actions.
#[derive(Debug, Clone, PartialEq)]
struct Episode {
    task: String,
    init: usize,
    success: bool,
    steps: usize,
    queries: usize,
    actions: Vec<[f32; 7]>,
}

fn require_wheel() {
    let ok =
        Command::new(venv::python()).args(["-c", "import vla_lt, openpi_client"]).status().is_ok_and(|s| s.success());
    assert!(ok, "the venv has no vla_lt wheel or no openpi-client: run scripts/setup.sh (it builds and installs both)");
}

fn strip_ansi(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    let mut chars = s.chars();
    while let Some(c) = chars.next() {
        if c == '\u{1b}' {
            for d in chars.by_ref() {
                if d.is_ascii_alphabetic() {
                    break;
                }
            }
        } else {
            out.push(c);
        }
    }
    out
}

/// `(step, action)` of a `rollout step` debug line.
fn rollout_step(line: &str) -> Option<(usize, [f32; 7])> {
    let line = strip_ansi(line);
    if !line.contains("rollout step") {
        return None;
    }
    let step = line.split("step=").nth(1)?.split_whitespace().next()?.parse().ok()?;
    let list = line.split("action=[").nth(1)?.split(']').next()?;
    let v: Vec<f32> = list.split(',').map(|x| x.trim().parse().ok()).collect::<Option<_>>()?;
    Some((step, v.try_into().ok()?))
}

/// `vla eval` on the tasks' first init states of its plan, one worker, so its debug log holds
/// the episodes one after another, in the order `episodes.jsonl` records them.
fn reference() -> &'static Vec<Episode> {
    static REF: OnceLock<Vec<Episode>> = OnceLock::new();
    REF.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("eval");
        let o = venv::command(vla_exe())
            .args(["eval", "--checkpoint"])
            .arg(policy_dir())
            // The wheel and `vla serve` are driven by LIBERO's own loop (robosuite's `env.step`),
            // and the actions must match step for step, so the reference runs that loop too.
            .args(["--sim-loop", "python"])
            .args(["--tasks", TASKS, "--episodes", &EPISODES.to_string(), "--workers", "1", "--out"])
            .arg(&out)
            .env("RUST_LOG", "info,train::eval::rollout=debug")
            .output()
            .unwrap();
        let log = String::from_utf8_lossy(&o.stderr);
        assert!(o.status.success(), "vla eval failed:\n{}", &log[log.len().saturating_sub(4000)..]);
        let mut runs: Vec<Vec<[f32; 7]>> = Vec::new();
        for (step, action) in log.lines().filter_map(rollout_step) {
            if step == 1 {
                runs.push(Vec::new());
            }
            let run = runs.last_mut().expect("a rollout log that starts mid-episode");
            assert_eq!(run.len() + 1, step, "rollout steps out of order");
            run.push(action);
        }
        let text = std::fs::read_to_string(out.join("episodes.jsonl")).unwrap();
        let recs: Vec<serde_json::Value> = text.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
        assert_eq!(recs.len(), runs.len(), "one action log per recorded episode");
        recs.iter()
            .zip(runs)
            .map(|(r, actions)| Episode {
                task: r["task"].as_str().unwrap().to_string(),
                init: r["init"].as_u64().unwrap() as usize,
                success: r["success"].as_bool().unwrap(),
                steps: r["steps"].as_u64().unwrap() as usize,
                queries: r["queries"].as_u64().unwrap() as usize,
                actions,
            })
            .collect()
    })
}

/// The Python loop's episodes for the reference's tasks and init states.
fn python_loop(extra: &[&str]) -> Vec<Episode> {
    let mut by_task: BTreeMap<String, Vec<usize>> = BTreeMap::new();
    for e in reference() {
        by_task.entry(e.task.clone()).or_default().push(e.init);
    }
    let mut out = Vec::new();
    for (task, inits) in by_task {
        let inits: Vec<String> = inits.iter().map(|i| i.to_string()).collect();
        let o = venv::command(venv::python())
            .arg(script("libero_loop.py"))
            .args([
                "--task",
                &task,
                "--inits",
                &inits.join(","),
                "--fast-render",
                "--image-size",
                "128",
                "--max-steps",
                "350",
            ])
            .args(extra)
            .env("MUJOCO_GL", "egl")
            .output()
            .unwrap();
        assert!(o.status.success(), "libero_loop.py failed:\n{}", String::from_utf8_lossy(&o.stderr));
        for line in String::from_utf8_lossy(&o.stdout).lines().filter(|l| l.starts_with('{')) {
            let v: serde_json::Value = serde_json::from_str(line).unwrap();
            let actions = v["actions"]
                .as_array()
                .unwrap()
                .iter()
                .map(|a| {
                    let xs: Vec<f32> = a.as_array().unwrap().iter().map(|x| x.as_f64().unwrap() as f32).collect();
                    <[f32; 7]>::try_from(xs).unwrap()
                })
                .collect();
            out.push(Episode {
                task: v["task"].as_str().unwrap().to_string(),
                init: v["init"].as_u64().unwrap() as usize,
                success: v["success"].as_bool().unwrap(),
                steps: v["steps"].as_u64().unwrap() as usize,
                queries: v["queries"].as_u64().unwrap() as usize,
                actions,
            });
        }
    }
    out
}

/// Same outcomes and the same actions at every step; prints the figures.
fn assert_same(label: &str, got: &[Episode]) {
    let want = reference();
    assert_eq!(got.len(), want.len(), "{label}: episodes");
    let mut max_diff = 0f32;
    for w in want {
        let g = got
            .iter()
            .find(|g| g.task == w.task && g.init == w.init)
            .unwrap_or_else(|| panic!("{label}: no episode for {} init {}", w.task, w.init));
        let n = g.actions.len().min(w.actions.len());
        let first_diff = (0..n).find(|&t| g.actions[t] != w.actions[t]);
        for t in 0..n {
            for d in 0..7 {
                max_diff = max_diff.max((g.actions[t][d] - w.actions[t][d]).abs());
            }
        }
        println!(
            "{label}: {} init {}: success {} / {} (vla eval), steps {} / {}, queries {} / {}, first differing step {:?}",
            w.task, w.init, g.success, w.success, g.steps, w.steps, g.queries, w.queries, first_diff.map(|t| t + 1)
        );
        assert_eq!(
            first_diff,
            None,
            "{label}: {} init {}: actions differ at step {:?}: {:?} vs {:?}",
            w.task,
            w.init,
            first_diff.map(|t| t + 1),
            first_diff.map(|t| g.actions[t]),
            first_diff.map(|t| w.actions[t])
        );
        assert_eq!(
            (g.success, g.steps, g.queries),
            (w.success, w.steps, w.queries),
            "{label}: {} init {}",
            w.task,
            w.init
        );
    }
    let steps: usize = want.iter().map(|e| e.steps).sum();
    println!(
        "{label}: {} episodes, {steps} steps, every action bit-equal to vla eval's (max |difference| {max_diff})",
        want.len()
    );
}

#[test]
#[ignore = "needs scripts/setup.sh (LIBERO venv)"]
fn the_wheel_in_libero_s_own_loop_acts_exactly_as_vla_eval() {
    require_wheel();
    let got = python_loop(&["--via", "wheel", "--policy", policy_dir().to_str().unwrap()]);
    assert_same("wheel", &got);
}

/// `vla serve` on a free port, stopped on drop.
struct Server {
    child: Child,
    port: u16,
}

impl Server {
    fn start(extra: &[&str]) -> Self {
        let mut child = venv::command(vla_exe())
            .args(["serve", "--checkpoint"])
            .arg(policy_dir())
            .args(["--port", "0", "--host", "127.0.0.1"])
            .args(extra)
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .unwrap();
        // The server prints its address once it accepts connections: wait for that line.
        let mut line = String::new();
        BufReader::new(child.stdout.take().unwrap()).read_line(&mut line).unwrap();
        let port = line
            .split("127.0.0.1:")
            .nth(1)
            .and_then(|s| s.split(|c: char| !c.is_ascii_digit()).next())
            .and_then(|p| p.parse().ok())
            .unwrap_or_else(|| panic!("vla serve printed {line:?}"));
        Self { child, port }
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

#[test]
#[ignore = "needs scripts/setup.sh (LIBERO venv)"]
fn openpi_client_through_vla_serve_acts_exactly_as_vla_eval() {
    require_wheel();
    let server = Server::start(&[]);
    let got = python_loop(&["--via", "server", "--port", &server.port.to_string()]);
    assert_same("vla serve + openpi-client", &got);
}

fn run_script(name: &str, args: &[&str]) -> String {
    let o = venv::command(venv::python()).arg(script(name)).args(args).output().unwrap();
    let out = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(o.status.success(), "{name} failed:\n{out}\n{}", String::from_utf8_lossy(&o.stderr));
    print!("{out}");
    out
}

#[test]
#[ignore = "needs scripts/setup.sh (LIBERO venv)"]
fn the_server_answers_bad_input_with_a_message_and_keeps_serving() {
    require_wheel();
    let server = Server::start(&["--queue", "1", "--workers", "1"]);
    let out = run_script("serve_bad_input.py", &["--port", &server.port.to_string(), "--queue", "1"]);
    assert!(out.contains("all checks passed"), "{out}");
}

#[test]
#[ignore = "needs scripts/setup.sh (LIBERO venv)"]
fn the_wheel_reads_demos_and_tasks_and_raises_python_exceptions() {
    require_wheel();
    let dir = tempfile::tempdir().unwrap();
    let task = &data::tasks::CORE_TASKS[0].task;
    common::write_task_opts(dir.path(), task, 2, 5, 3, true);
    let file = dir.path().join(format!("{}_demo.hdf5", task.name));
    let r = data::format::DatasetReader::open(&file).unwrap();
    let d = r.read_demo(1).unwrap();
    // What Rust reads, for the script to compare numpy's arrays with.
    let expect = serde_json::json!({
        "demos": r.demo_names(),
        "actions": d.actions,
        "frame0_sum": d.agentview[0].data.iter().map(|&v| v as u64).sum::<u64>(),
        "frame0_first_pixel": d.agentview[0].data[..3],
        "ee_states": d.ee_states,
    });
    let expect_path = dir.path().join("expect.json");
    std::fs::write(&expect_path, expect.to_string()).unwrap();
    let out = run_script(
        "package_checks.py",
        &[
            "--policy",
            policy_dir().to_str().unwrap(),
            "--demo-file",
            file.to_str().unwrap(),
            "--expect",
            expect_path.to_str().unwrap(),
        ],
    );
    assert!(out.contains("all checks passed"), "{out}");
}

#[test]
fn rollout_debug_lines_parse() {
    let l = "\u{1b}[2m2026\u{1b}[0m DEBUG train::eval::rollout: rollout step \u{1b}[3mstep\u{1b}[0m\u{1b}[2m=\u{1b}[0m12 \u{1b}[3maction\u{1b}[0m\u{1b}[2m=\u{1b}[0m[0.1, -0.25, 0.0, 1e-3, 0.5, -0.5, 1.0] ee=[0.1, 0.2, 0.3]";
    assert_eq!(rollout_step(l), Some((12, [0.1, -0.25, 0.0, 1e-3, 0.5, -0.5, 1.0])));
    assert_eq!(rollout_step("INFO something else"), None);
}
