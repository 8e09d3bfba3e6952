//! What a campaign puts on disk before its steps run. Restored runs
//! (`crate::campaign::restore`): each committed record copied into its run's evaluation
//! directory, never over one already there, and, into a timings log this run starts, the
//! restored steps' lines of their records' `timings.jsonl` (so the compute table keeps what
//! those steps cost). A datagen that comes `after` another, into a directory that does not
//! exist yet: the other's task files copied in first, so `vla datagen` makes only the demos
//! they lack. Both write through a temporary name and rename, so nothing is left half-made.
use crate::campaign::complete::{status, Status};
use crate::campaign::{Grow, Plan};
use anyhow::{Context, Result};
use std::path::{Path, PathBuf};

fn tmp_of(p: &Path) -> PathBuf {
    PathBuf::from(format!("{}.tmp", p.display()))
}

/// Copies `files` into a new directory `dir` (through `dir.tmp`).
fn new_dir_with(dir: &Path, files: &[PathBuf]) -> Result<()> {
    let tmp = tmp_of(dir);
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).with_context(|| format!("removing {}", tmp.display()))?;
    }
    std::fs::create_dir_all(&tmp).with_context(|| format!("creating {}", tmp.display()))?;
    for f in files {
        let to = tmp.join(f.file_name().context("a file without a name")?);
        std::fs::copy(f, &to).with_context(|| format!("copying {} to {}", f.display(), to.display()))?;
    }
    std::fs::rename(&tmp, dir).with_context(|| format!("renaming {} to {}", tmp.display(), dir.display()))
}

/// The restored evaluations and their timings lines.
pub fn restore(plan: &Plan) -> Result<()> {
    if plan.restores.is_empty() {
        return Ok(());
    }
    let log = plan.timings();
    let fresh = !log.exists();
    for r in &plan.restores {
        if r.eval_dir.exists() {
            println!("keep    {} (not restored from {})", r.eval_dir.display(), r.from.display());
            continue;
        }
        new_dir_with(&r.eval_dir, std::slice::from_ref(&r.record))?;
        println!("restore {} from {}", r.eval_dir.display(), r.record.display());
    }
    if !fresh {
        return Ok(());
    }
    let mut lines = String::new();
    for s in &plan.steps {
        let Status::Restored(from) = status(&s.check) else { continue };
        let Ok(text) = std::fs::read_to_string(from.join("timings.jsonl")) else { continue };
        for l in text.lines() {
            let v: Option<serde_json::Value> = serde_json::from_str(l).ok();
            if v.as_ref().and_then(|v| v.get("step")).and_then(|s| s.as_str()) == Some(s.name.as_str()) {
                lines.push_str(l);
                lines.push('\n');
            }
        }
    }
    if !lines.is_empty() {
        std::fs::create_dir_all(&plan.state).with_context(|| format!("creating {}", plan.state.display()))?;
        crate::rundir::write_atomic(&log, lines.as_bytes())?;
        println!("{} starts with the restored steps' timings", log.display());
    }
    Ok(())
}

/// A grown datagen's starting task files (nothing when its directory exists or there are none).
pub fn grow(g: &Grow) -> Result<()> {
    if g.out.exists() {
        return Ok(());
    }
    let Ok(entries) = std::fs::read_dir(&g.from) else { return Ok(()) };
    let mut files: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.to_str().is_some_and(|s| s.ends_with("_demo.hdf5")))
        .collect();
    if files.is_empty() {
        return Ok(());
    }
    files.sort();
    new_dir_with(&g.out, &files)?;
    println!("{} starts from the task files of {} (copied into {})", g.step, g.from.display(), g.out.display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::campaign::expand::Check;
    use crate::campaign::restore::Restore;
    use crate::campaign::{Step, StepKind};

    fn step(name: &str, check: Check) -> Step {
        Step {
            name: name.into(),
            kind: StepKind::Eval,
            args: vec![],
            resume_if: None,
            needs: vec![],
            cpus: 1,
            minutes: None,
            check,
        }
    }

    #[test]
    fn records_are_copied_in_never_over_an_evaluation_and_start_the_log() {
        let d = tempfile::tempdir().unwrap();
        let rec = d.path().join("records");
        for r in ["lt", "apa"] {
            std::fs::create_dir_all(rec.join(r)).unwrap();
            std::fs::write(rec.join(r).join("eval.json"), format!("{{\"{r}\":1}}")).unwrap();
        }
        std::fs::write(
            rec.join("timings.jsonl"),
            "{\"step\":\"eval:lt\",\"wall_s\":60}\n{\"step\":\"compare:apa\",\"wall_s\":1}\n{\"step\":\"eval:apa\",\"wall_s\":70}\n",
        )
        .unwrap();
        let runs = d.path().join("runs");
        std::fs::create_dir_all(runs.join("apa").join("eval")).unwrap();
        std::fs::write(runs.join("apa").join("eval").join("eval.json"), "mine").unwrap();
        let restored = Check::Restored { from: rec.clone() };
        let r = |n: &str| Restore {
            condition: n.into(),
            from: rec.clone(),
            record: rec.join(n).join("eval.json"),
            eval_dir: runs.join(n).join("eval"),
        };
        let plan = Plan {
            about: String::new(),
            state: d.path().join("state"),
            steps: vec![
                step("eval:lt", restored.clone()),
                step("eval:apa", restored),
                step("compare:apa", Check::Always),
            ],
            restores: vec![r("lt"), r("apa")],
            grows: vec![],
        };
        restore(&plan).unwrap();
        assert_eq!(std::fs::read_to_string(runs.join("lt/eval/eval.json")).unwrap(), "{\"lt\":1}");
        assert_eq!(std::fs::read_to_string(runs.join("apa/eval/eval.json")).unwrap(), "mine");
        assert!(!runs.join("lt/eval.tmp").exists());
        let log = std::fs::read_to_string(plan.timings()).unwrap();
        assert_eq!(log, "{\"step\":\"eval:lt\",\"wall_s\":60}\n{\"step\":\"eval:apa\",\"wall_s\":70}\n");
        // A log that exists already is left as it is.
        std::fs::write(plan.timings(), "x\n").unwrap();
        restore(&plan).unwrap();
        assert_eq!(std::fs::read_to_string(plan.timings()).unwrap(), "x\n");
    }

    #[test]
    fn a_grown_datagen_starts_from_the_task_files_only_into_a_new_directory() {
        let d = tempfile::tempdir().unwrap();
        let (lt, full) = (d.path().join("lt"), d.path().join("full"));
        let g = Grow { step: "datagen:full".into(), from: lt.clone(), out: full.clone() };
        grow(&g).unwrap();
        assert!(!full.exists(), "nothing to grow from: no directory made");
        std::fs::create_dir_all(&lt).unwrap();
        std::fs::write(lt.join("a_demo.hdf5"), "a").unwrap();
        std::fs::write(lt.join("notes.txt"), "n").unwrap();
        grow(&g).unwrap();
        assert_eq!(std::fs::read_to_string(full.join("a_demo.hdf5")).unwrap(), "a");
        assert!(!full.join("notes.txt").exists() && lt.join("a_demo.hdf5").exists());
        std::fs::write(lt.join("b_demo.hdf5"), "b").unwrap();
        grow(&g).unwrap();
        assert!(!full.join("b_demo.hdf5").exists(), "an existing directory is left as it is");
    }
}
