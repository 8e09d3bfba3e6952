//! `--ray ADDRESS`: the plan handed to Ray. The expanded plan goes to `STATE/plan.json` (each
//! step's name, the steps it needs, its CPUs; the `vla` binary, the campaign file and the
//! working directory) and the driver `scripts/ray_campaign.py` (compiled in, written beside the
//! plan) runs under the Ray venv's Python (`$VLA_RAY_VENV`, else `.venv-ray`, made by
//! scripts/setup_ray.sh): each step one Ray task with its CPUs, its needs as object refs,
//! running `vla campaign step FILE NAME` on a directory every node shares. No scheduling is
//! done here; without `--ray` nothing needs Ray.
use crate::campaign::Plan;
use anyhow::{bail, Context, Result};
use std::path::{Path, PathBuf};
use std::process::Command;

const DRIVER: &str = include_str!("../../../../../scripts/ray_campaign.py");

/// The plan as the driver reads it.
fn plan_json(file: &Path, plan: &Plan, eval_shards: Option<usize>, sets: &[String]) -> Result<serde_json::Value> {
    let cwd = std::env::current_dir().context("reading the working directory")?;
    let vla = std::env::current_exe().context("locating the vla executable")?;
    let mut extra = Vec::new();
    if let Some(n) = eval_shards {
        extra.extend(["--eval-shards".to_string(), n.to_string()]);
    }
    // Every task expands the same plan: the same overrides.
    for s in sets {
        extra.extend(["--set".to_string(), s.clone()]);
    }
    let steps: Vec<serde_json::Value> = plan
        .steps
        .iter()
        .map(|s| serde_json::json!({"name": s.name, "needs": s.needs, "cpus": s.cpus, "kind": s.kind, "args": s.args}))
        .collect();
    Ok(serde_json::json!({
        "file": file, "vla": vla, "cwd": cwd, "extra_args": extra, "state": plan.state, "steps": steps,
    }))
}

/// The Ray venv's Python: `$VLA_RAY_VENV`, else the first `.venv-ray` above the executable
/// (target/release/vla in the repository) or the working directory.
fn ray_python() -> Option<PathBuf> {
    let py = |v: &Path| v.join("bin").join("python");
    if let Some(v) = std::env::var_os("VLA_RAY_VENV") {
        return Some(py(Path::new(&v)));
    }
    let mut roots: Vec<PathBuf> = Vec::new();
    if let Ok(exe) = std::env::current_exe() {
        roots.extend(exe.ancestors().skip(1).map(|a| a.join(".venv-ray")));
    }
    if let Ok(cwd) = std::env::current_dir() {
        roots.extend(cwd.ancestors().map(|a| a.join(".venv-ray")));
    }
    roots.iter().map(|r| py(r)).find(|p| p.exists())
}

pub fn run(file: &Path, plan: &Plan, address: &str, eval_shards: Option<usize>, sets: &[String]) -> Result<()> {
    let Some(py) = ray_python().filter(|p| p.exists()) else {
        bail!("--ray: no Ray venv (.venv-ray; run scripts/setup_ray.sh, or set VLA_RAY_VENV)");
    };
    std::fs::create_dir_all(&plan.state).with_context(|| format!("creating {}", plan.state.display()))?;
    let json = serde_json::to_vec_pretty(&plan_json(file, plan, eval_shards, sets)?)?;
    let plan_file = plan.state.join("plan.json");
    crate::rundir::write_atomic(&plan_file, &json)?;
    let driver = plan.state.join("ray_campaign.py");
    crate::rundir::write_atomic(&driver, DRIVER.as_bytes())?;
    println!("ray: {} steps to {address} ({})", plan.steps.len(), plan_file.display());
    let st = Command::new(&py)
        .arg(&driver)
        .arg("--plan")
        .arg(&plan_file)
        .args(["--address", address])
        .status()
        .with_context(|| format!("starting {}", py.display()))?;
    if !st.success() {
        bail!("the Ray campaign did not finish ({st}); rerun to continue (complete steps are skipped)");
    }
    Ok(())
}
