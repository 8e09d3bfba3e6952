//! Shared helpers of the format_* integration tests: deterministic demos whose every value
//! is a formula of (demo, step, column), so a reader can be checked without a stored copy,
//! and the venv Python the h5py interop tests run.

#![allow(dead_code)]

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use data::format::{AttrValue, DatasetHeader, Demo, Image, ImageConvention};

pub const STATE_DIM: usize = 11;
pub const INSTRUCTION: &str = "put the black bowl on the plate";

/// The formulas, shared with tests/python/*.py.
pub fn pixel(demo: usize, t: usize, y: usize, x: usize, c: usize) -> u8 {
    ((y * 7 + x * 3 + c * 50 + t * 11 + demo * 5) % 256) as u8
}
pub fn wrist_pixel(demo: usize, t: usize, y: usize, x: usize, c: usize) -> u8 {
    255 - pixel(demo, t, y, x, c)
}
pub fn action(demo: usize, t: usize, j: usize) -> f64 {
    demo as f64 + t as f64 * 0.01 + j as f64 * 0.1
}
pub fn state(demo: usize, t: usize, j: usize) -> f64 {
    demo as f64 * 100.0 + t as f64 + j as f64 * 0.001
}
pub fn prop(demo: usize, t: usize, j: usize, base: f64) -> f64 {
    base + demo as f64 * 0.5 + t as f64 * 0.25 + j as f64 * 0.125
}

pub fn image(h: usize, w: usize, f: impl Fn(usize, usize, usize) -> u8) -> Image {
    let mut data = Vec::with_capacity(h * w * 3);
    for y in 0..h {
        for x in 0..w {
            for c in 0..3 {
                data.push(f(y, x, c));
            }
        }
    }
    Image::new(h, w, data).unwrap()
}

fn row<const N: usize>(f: impl Fn(usize) -> f64) -> [f64; N] {
    std::array::from_fn(f)
}

/// Demo `d` with `t` steps, upright `h`x`w` frames, wrist camera if asked.
pub fn make_demo(d: usize, t: usize, h: usize, w: usize, wrist: bool) -> Demo {
    let mut extra = BTreeMap::new();
    extra.insert("source_seed".to_string(), AttrValue::Int(1000 + d as i64));
    extra.insert("flag_matches_official_init".to_string(), AttrValue::Bool(d & 1 == 0));
    extra.insert("note".to_string(), AttrValue::Text(format!("demo {d}")));
    extra.insert("score".to_string(), AttrValue::Float(0.5 + d as f64));
    Demo {
        actions: (0..t).map(|s| row(|j| action(d, s, j))).collect(),
        states: (0..t).map(|s| (0..STATE_DIM).map(|j| state(d, s, j)).collect()).collect(),
        robot_states: (0..t).map(|s| row(|j| prop(d, s, j, 9.0))).collect(),
        rewards: (0..t).map(|s| u8::from(s + 1 == t)).collect(),
        dones: (0..t).map(|s| u8::from(s + 1 == t)).collect(),
        agentview: (0..t).map(|s| image(h, w, |y, x, c| pixel(d, s, y, x, c))).collect(),
        eye_in_hand: wrist.then(|| (0..t).map(|s| image(h, w, |y, x, c| wrist_pixel(d, s, y, x, c))).collect()),
        gripper_states: (0..t).map(|s| row(|j| prop(d, s, j, 2.0))).collect(),
        joint_states: (0..t).map(|s| row(|j| prop(d, s, j, 7.0))).collect(),
        ee_states: (0..t).map(|s| row(|j| prop(d, s, j, 6.0))).collect(),
        init_state: (0..STATE_DIM).map(|j| state(d, 0, j)).collect(),
        model_file: format!("<mujoco model=\"demo{d}\"/>"),
        extra,
    }
}

pub fn header(conv: ImageConvention) -> DatasetHeader {
    DatasetHeader {
        env_name: "Libero_Tabletop_Manipulation".into(),
        problem_info: DatasetHeader::libero_problem_info("libero_tabletop_manipulation", INSTRUCTION),
        bddl_file_name: "libero/bddl_files/libero_spatial/task.bddl".into(),
        bddl_file_content: "(define (problem LIBERO_Tabletop_Manipulation))".into(),
        env_args: serde_json::json!({"type": 1, "env_name": "Libero_Tabletop_Manipulation",
            "env_kwargs": {"camera_heights": 8, "control_freq": 20}}),
        image_convention: conv,
    }
}

/// The workspace's one venv locator (not every test binary that includes this module uses it).
#[allow(unused_imports)]
pub use test_support::venv;

/// The venv interpreter (panics with the setup instruction when the venv is missing).
pub fn venv_python() -> PathBuf {
    venv::python()
}

/// Serialises the tests of one binary that spawn processes. libhdf5 opens files without
/// O_CLOEXEC; the format code marks descriptors close-on-exec right after opening, but a child
/// spawned by another test thread inside that window would inherit a descriptor and its lock.
pub fn spawn_guard() -> std::sync::MutexGuard<'static, ()> {
    static LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    LOCK.lock().unwrap_or_else(|e| e.into_inner())
}

/// Runs tests/python/<script> with args; panics with its output when it fails.
pub fn run_python(script: &str, args: &[&str]) -> String {
    let script_path = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/python").join(script);
    let out = Command::new(venv_python())
        .env("PYTHONDONTWRITEBYTECODE", "1")
        .arg(&script_path)
        .args(args)
        .output()
        .expect("spawn python");
    let stdout = String::from_utf8_lossy(&out.stdout).to_string();
    let stderr = String::from_utf8_lossy(&out.stderr).to_string();
    assert!(out.status.success(), "{script} {args:?} failed ({}):\nstdout:\n{stdout}\nstderr:\n{stderr}", out.status);
    stdout
}
