//! Shared fixtures of the trainer tests: small synthetic LIBERO-layout datasets written with the
//! project's own writer (the trainer is under test here, not the simulator), and config files.
#![allow(dead_code)]

/// The workspace's one venv locator (not every test binary that includes this module uses it).
#[allow(unused_imports)]
pub use test_support::venv;

use data::format::{DatasetHeader, DatasetWriter, Demo, Image, ImageConvention};
use data::tasks::Task;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The paper's experiment configs in `configs/` (Tables 1-5): one recipe, `lt.toml`'s, trained on
/// other streams. `paper_configs.rs` checks they share it; `export_policy.rs` that each accepts
/// `models/pretrain` as `train.init_from`.
pub const PAPER_CONFIGS: [&str; 8] = [
    "lt.toml",
    "full.toml",
    "apa.toml",
    "apa_aug_only.toml",
    "apa_format_only.toml",
    "resample_q025.toml",
    "resample_q050.toml",
    "resample_q075.toml",
];

/// Writes `demos` synthetic demos of `len` steps for `task` into `root/<task>_demo.hdf5`.
/// Frames carry a pattern that depends on the step so that images relate to actions.
pub fn write_task(root: &Path, task: &Task, demos: usize, len: usize, seed: u64) {
    write_task_opts(root, task, demos, len, seed, false);
}

/// `write_task`, with a wrist camera (`obs/eye_in_hand_rgb`, the agentview pattern inverted)
/// when `wrist`.
pub fn write_task_opts(root: &Path, task: &Task, demos: usize, len: usize, seed: u64, wrist: bool) {
    let header = DatasetHeader {
        env_name: task.name.into(),
        problem_info: DatasetHeader::libero_problem_info(task.name, task.bddl_language),
        bddl_file_name: format!("{}.bddl", task.name),
        bddl_file_content: String::new(),
        env_args: serde_json::json!({}),
        image_convention: ImageConvention::OpenCv,
    };
    std::fs::create_dir_all(root).unwrap();
    let mut w = DatasetWriter::create(root.join(format!("{}_demo.hdf5", task.name)), &header).unwrap();
    for d in 0..demos {
        let mut demo = Demo { init_state: vec![0.0; 4], model_file: "<mujoco/>".into(), ..Default::default() };
        for t in 0..len {
            let phase = (t as f64 / len as f64 + d as f64 * 0.1 + seed as f64 * 0.01) * std::f64::consts::TAU;
            let a = [
                phase.sin() * 0.5,
                phase.cos() * 0.5,
                0.2 * (2.0 * phase).sin(),
                0.0,
                0.0,
                0.05,
                if t * 2 < len { -1.0 } else { 1.0 },
            ];
            let mut img = vec![0u8; 64 * 64 * 3];
            for (i, px) in img.iter_mut().enumerate() {
                *px = ((i / 3 % 64) as f64 * 2.0 + 100.0 * (1.0 + phase.sin())) as u8;
            }
            demo.actions.push(a);
            demo.states.push(vec![t as f64, 0.0, 0.0, 0.0]);
            demo.robot_states.push([0.0; 9]);
            demo.rewards.push(0);
            demo.dones.push(u8::from(t + 1 == len));
            if wrist {
                let inv: Vec<u8> = img.iter().map(|v| 255 - v).collect();
                demo.eye_in_hand.get_or_insert_with(Vec::new).push(Image::new(64, 64, inv).unwrap());
            }
            demo.agentview.push(Image::new(64, 64, img).unwrap());
            demo.gripper_states.push([0.04, -0.04]);
            demo.joint_states.push([0.0; 7]);
            demo.ee_states.push([0.1 * phase.sin(), 0.0, 1.0, std::f64::consts::PI, 0.0, 0.0]);
        }
        w.add_demo(&demo).unwrap();
    }
    w.finish().unwrap();
}

/// A dataset with Core tasks 1 and 4 (agentview only).
pub fn dataset(root: &Path) {
    write_task(root, &data::tasks::CORE_TASKS[0].task, 4, 24, 1);
    write_task(root, &data::tasks::CORE_TASKS[3].task, 3, 20, 2);
}

/// The same dataset with the wrist camera.
pub fn dataset_with_wrist(root: &Path) {
    write_task_opts(root, &data::tasks::CORE_TASKS[0].task, 4, 24, 1, true);
    write_task_opts(root, &data::tasks::CORE_TASKS[3].task, 3, 20, 2, true);
}

pub fn config(dir: &Path, root: &Path, out: &Path, extra: &str) -> PathBuf {
    let text = format!(
        "[model]\npreset = \"tiny\"\n[data]\nroot = \"{}\"\ntasks = \"core:1,4\"\ncounts = \"4,3\"\n[train]\nout = \"{}\"\nsteps = 16\nbatch_size = 8\nlog_every = 1\ncheckpoint_every = 4\nseed = 5\n[optim]\nwarmup_steps = 3\n{extra}\n",
        root.display(),
        out.display()
    );
    let p = dir.join(format!("cfg-{}.toml", out.file_name().and_then(|n| n.to_str()).unwrap_or("x")));
    std::fs::write(&p, text).unwrap();
    p
}

pub fn train(config: &Path, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_train"))
        .arg("--config")
        .arg(config)
        .args(args)
        .env("RAYON_NUM_THREADS", "2")
        .output()
        .unwrap()
}

/// (step, loss) of every training line of `metrics.jsonl`.
pub fn losses(run: &Path) -> Vec<(u64, f64)> {
    metric(run, "loss")
}

/// (step, value) of every `metrics.jsonl` line that has `key` (validation lines have `val_loss`).
pub fn metric(run: &Path, key: &str) -> Vec<(u64, f64)> {
    std::fs::read_to_string(run.join("metrics.jsonl"))
        .unwrap()
        .lines()
        .filter_map(|l| {
            let v: serde_json::Value = serde_json::from_str(l).unwrap();
            Some((v["step"].as_u64().unwrap(), v.get(key)?.as_f64().unwrap()))
        })
        .collect()
}

/// `vla datagen` of `counts` demos of `tasks` as the tests run it: one worker, 64 px frames,
/// fast render (the caller adds the seed, the output directory and anything else).
pub fn datagen_args<'a>(tasks: &'a str, counts: &'a str) -> [&'a str; 10] {
    ["datagen", "--tasks", tasks, "--counts", counts, "--workers", "1", "--fast-render", "--image-size", "64"]
}

/// `--set <kv>` for each of `kv`, the overrides of a `train` / `vla augment` command line.
pub fn sets<'a>(kv: &[&'a str]) -> Vec<&'a str> {
    kv.iter().flat_map(|s| ["--set", *s]).collect()
}

pub fn text(o: &Output) -> String {
    format!("{}\n{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr))
}

/// How long [`wait_for`] waits at most: far beyond any event the tests wait for (seconds to a
/// few minutes on a loaded 2-core machine), only so that a child that hangs without exiting fails
/// the test instead of stalling the suite.
pub const WAIT_CAP: std::time::Duration = std::time::Duration::from_secs(20 * 60);

/// Waits for an event (`happened()`: a file appears, a log line is written), checking every
/// 10 ms; panics naming `what` if `child` exits first, or (killing it) if neither happens within
/// [`WAIT_CAP`]. The event or the child's end decides; the cap only catches a hang.
pub fn wait_for(child: &mut std::process::Child, what: &str, happened: impl Fn() -> bool) {
    let start = std::time::Instant::now();
    while !happened() {
        if let Some(st) = child.try_wait().expect("polling the child") {
            panic!("the child exited ({st}) before {what}");
        }
        if start.elapsed() > WAIT_CAP {
            let _ = child.kill();
            let _ = child.wait();
            panic!(
                "still waiting for {what} after {} min, the child running: killed it (hung?)",
                WAIT_CAP.as_secs() / 60
            );
        }
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
}

/// Spawns `c`, waits for `event` (as [`wait_for`], with its cap), SIGKILLs it. Returns false when
/// `c` finished first (successfully: a failure before the kill fails the test).
pub fn kill_when(mut c: std::process::Command, what: &str, event: impl Fn() -> bool) -> bool {
    use std::process::Stdio;
    let mut child = c.stdout(Stdio::null()).stderr(Stdio::null()).spawn().expect("spawning the program");
    let start = std::time::Instant::now();
    loop {
        if event() {
            child.kill().expect("SIGKILL");
            child.wait().expect("reaping the killed child");
            return true;
        }
        if let Some(st) = child.try_wait().expect("polling the child") {
            assert!(st.success(), "{what}: the program failed before the kill ({st})");
            return false;
        }
        if start.elapsed() > WAIT_CAP {
            let _ = child.kill();
            panic!("{what}: still running after {} min without the event (hung?)", WAIT_CAP.as_secs() / 60);
        }
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
}
