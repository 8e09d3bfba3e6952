//! One step run as a subprocess (`vla <args>`), unless its output is complete; each attempt's
//! wall time and machine appended to the campaign's timings log, in the format
//! `vla report --timings` reads (`{"step", "status",
//! "wall_s", "started", "finished", "machine"}`, status `done`, `failed` or `interrupted`).
//! The program runs in its own process group, so a stop (SIGINT, SIGTERM, SIGHUP) reaches it
//! once, from here: it stops the way it stops alone (train writes a checkpoint), and the
//! attempt is logged `interrupted`.
use crate::campaign::complete::{status, Status};
use crate::campaign::machine::this_machine;
use crate::campaign::{Plan, Step};
use anyhow::{bail, Context, Result};
use serde::Serialize;
use signal_hook::consts::{SIGHUP, SIGINT, SIGTERM};
use std::io::Write;
use std::os::unix::process::CommandExt;
use std::process::Command;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Instant, SystemTime, UNIX_EPOCH};

#[derive(Debug, PartialEq)]
pub enum Outcome {
    Skipped,
    Done,
}

/// One line of the timings log.
#[derive(Serialize)]
struct Attempt<'a> {
    step: &'a str,
    status: &'a str,
    wall_s: u64,
    started: String,
    finished: String,
    machine: String,
}

/// `YYYY-MM-DDTHH:MM:SSZ` of now.
fn now() -> String {
    let secs = SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_secs());
    let d = crate::cmd::export::utc_date(secs);
    format!("{}T{}:{:02}Z", &d[..10], &d[11..16], secs % 60)
}

/// Appends one line in a single write (concurrent Ray tasks append to the same log).
fn log_attempt(plan: &Plan, a: &Attempt) -> Result<()> {
    let path = plan.timings();
    let mut line = serde_json::to_string(a)?;
    line.push('\n');
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&path)
        .with_context(|| format!("opening {}", path.display()))?;
    f.write_all(line.as_bytes()).with_context(|| format!("appending to {}", path.display()))
}

/// The `vla` binary the steps run: this one.
fn vla() -> Result<std::path::PathBuf> {
    std::env::current_exe().context("locating the vla executable")
}

pub fn run_one(plan: &Plan, step: &Step) -> Result<Outcome> {
    let before = status(&step.check);
    if let Status::Restored(from) = &before {
        println!("skip  {} (restored from {})", step.name, from.display());
        return Ok(Outcome::Skipped);
    }
    if before.is_complete() {
        println!("skip  {} (complete)", step.name);
        return Ok(Outcome::Skipped);
    }
    if let Some(g) = plan.grows.iter().find(|g| g.step == step.name) {
        super::prepare::grow(g)?;
    }
    std::fs::create_dir_all(&plan.state).with_context(|| format!("creating {}", plan.state.display()))?;
    let args = step.args_now();
    println!("== {}: vla {}", step.name, args.join(" "));
    let (t0, started) = (Instant::now(), now());
    let mut cmd = Command::new(vla()?);
    // A step started by a Ray worker must not hand Ray's interpreter settings to the program's
    // embedded Python (which finds the project venv itself).
    cmd.args(&args).process_group(0).env_remove("PYTHONPATH").env_remove("PYTHONHOME").env_remove("VIRTUAL_ENV");
    let mut child = cmd.spawn().with_context(|| format!("starting vla for step {}", step.name))?;
    let stopped = Arc::new(AtomicBool::new(false));
    let mut signals = signal_hook::iterator::Signals::new([SIGINT, SIGTERM, SIGHUP])?;
    let handle = signals.handle();
    let (pid, flag) = (child.id() as libc::pid_t, Arc::clone(&stopped));
    let forward = std::thread::spawn(move || {
        for sig in signals.forever() {
            flag.store(true, Ordering::SeqCst);
            // SAFETY: kill(2) with the pid of a child this process has not yet reaped.
            unsafe { libc::kill(pid, sig) };
        }
    });
    let exit = child.wait();
    handle.close();
    let _ = forward.join();
    let exit = exit.with_context(|| format!("waiting for step {}", step.name))?;
    let outcome = if stopped.load(Ordering::SeqCst) {
        "interrupted"
    } else if exit.success() {
        "done"
    } else {
        "failed"
    };
    let a = Attempt {
        step: &step.name,
        status: outcome,
        wall_s: t0.elapsed().as_secs_f64().round() as u64,
        started,
        finished: now(),
        machine: this_machine(),
    };
    log_attempt(plan, &a)?;
    match outcome {
        "interrupted" => {
            bail!("step {} stopped by a signal; rerun to continue (complete steps are skipped)", step.name)
        }
        "failed" => bail!("step {} failed ({exit}); fix the cause and rerun (complete steps are skipped)", step.name),
        _ => {}
    }
    match status(&step.check) {
        Status::Complete | Status::Always | Status::Restored(_) => Ok(Outcome::Done),
        Status::Partial(why) => bail!("step {} exited 0 but its output is not complete: {why}", step.name),
        Status::Missing => bail!("step {} exited 0 but left no output", step.name),
    }
}

/// Every step in plan order, here; stops at the first that fails.
pub fn run_all(plan: &Plan) -> Result<()> {
    let (mut ran, mut skipped) = (0, 0);
    for step in &plan.steps {
        match run_one(plan, step)? {
            Outcome::Done => ran += 1,
            Outcome::Skipped => skipped += 1,
        }
    }
    println!("campaign complete: {ran} steps run, {skipped} complete already; timings in {}", plan.timings().display());
    Ok(())
}
