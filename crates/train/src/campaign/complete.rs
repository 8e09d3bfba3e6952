//! Is a step's output complete? Read from the files each program writes last, so the answer
//! is the same on any machine that has the outputs (no marker of the campaign's own): a
//! dataset whose every task file holds its demos with no half-made parts, an APA manifest
//! written `complete`, a run whose `last` checkpoint has trained every step it was asked for
//! (not a stop's), and otherwise the one file a program writes at its end (`best`, `eval.json`,
//! `compare.md`, `provenance.json`). A step that is not complete runs (again); every program
//! continues its own output, so a partial step resumes rather than starts over.
use super::expand::Check;
use data::task_set::{parse_counts, parse_task_set, DemoCount};
use std::path::Path;

/// The part of a checkpoint's `state.json` (`trainer::checkpoint::TrainState`) that says how far
/// the run got.
#[derive(serde::Deserialize)]
struct Progress {
    step: usize,
    total_steps: usize,
    #[serde(default)]
    stopped: bool,
}

#[derive(Debug, Clone, PartialEq)]
pub enum Status {
    Complete,
    /// Some of the output is there (the step resumes it); why it is not complete.
    Partial(String),
    Missing,
    /// Runs every time.
    Always,
    /// Done: committed records in this directory stand for the output.
    Restored(std::path::PathBuf),
}

impl Status {
    pub fn is_complete(&self) -> bool {
        matches!(self, Status::Complete | Status::Restored(_))
    }
}

pub fn status(check: &Check) -> Status {
    match check {
        Check::Always => Status::Always,
        Check::Restored { from } => Status::Restored(from.clone()),
        Check::File { path } => {
            if path.exists() {
                Status::Complete
            } else if path.parent().is_some_and(|p| p.exists()) {
                Status::Partial(format!("no {} yet", path.display()))
            } else {
                Status::Missing
            }
        }
        Check::Augment { out } => augment(out),
        Check::Train { run } => train(run),
        Check::Datagen { out, tasks, counts } => datagen(out, tasks, counts),
    }
}

fn augment(out: &Path) -> Status {
    let m = out.join("apa-manifest.json");
    if !out.exists() {
        return Status::Missing;
    }
    let v: Option<serde_json::Value> = std::fs::read_to_string(&m).ok().and_then(|t| serde_json::from_str(&t).ok());
    match v.as_ref().and_then(|v| v.get("complete")).and_then(|c| c.as_bool()) {
        Some(true) => Status::Complete,
        _ => Status::Partial(format!("{} is not written complete", m.display())),
    }
}

fn train(run: &Path) -> Status {
    if !run.join("last").exists() {
        return if run.exists() { Status::Partial("no checkpoint yet".into()) } else { Status::Missing };
    }
    let st = crate::rundir::resolve_checkpoint(&run.join("last")).ok().and_then(|ck| {
        std::fs::read_to_string(ck.join("state.json")).ok().and_then(|t| serde_json::from_str::<Progress>(&t).ok())
    });
    match st {
        Some(s) if s.step >= s.total_steps && !s.stopped => Status::Complete,
        Some(s) => Status::Partial(format!("step {} of {}", s.step, s.total_steps)),
        None => Status::Partial(format!("{}/last names no readable checkpoint", run.display())),
    }
}

fn datagen(out: &Path, tasks: &str, counts: &str) -> Status {
    if !out.exists() {
        return Status::Missing;
    }
    let (tasks, counts) = match parse_task_set(tasks).and_then(|t| parse_counts(counts, &t).map(|c| (t, c))) {
        Ok(x) => x,
        Err(e) => return Status::Partial(format!("{e}")),
    };
    let mut short = Vec::new();
    for (t, c) in tasks.iter().zip(&counts) {
        let file = crate::cmd::datagen::task_file(out, t);
        let have = if out.join(".parts").join(t.name).exists() {
            None
        } else {
            data::format::DatasetReader::open(&file).ok().map(|r| r.num_demos())
        };
        let want = match c {
            DemoCount::Exactly(n) => *n,
            DemoCount::All => 1,
        };
        if have.is_none_or(|h| h < want) {
            short.push(format!("{} {}/{want}", t.name, have.unwrap_or(0)));
        }
    }
    if short.is_empty() {
        Status::Complete
    } else {
        Status::Partial(format!("{} of {} tasks short of their demos ({})", short.len(), tasks.len(), short[0]))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    fn file(path: PathBuf) -> Check {
        Check::File { path }
    }

    #[test]
    fn a_file_check_tells_missing_partial_and_complete() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("eval").join("eval.json");
        assert_eq!(status(&file(p.clone())), Status::Missing);
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        assert!(matches!(status(&file(p.clone())), Status::Partial(_)));
        std::fs::write(&p, "{}").unwrap();
        assert_eq!(status(&file(p)), Status::Complete);
        assert_eq!(status(&Check::Always), Status::Always);
    }

    #[test]
    fn an_augment_is_complete_only_once_its_manifest_says_so() {
        let d = tempfile::tempdir().unwrap();
        let out = d.path().join("aug");
        assert_eq!(status(&Check::Augment { out: out.clone() }), Status::Missing);
        std::fs::create_dir_all(&out).unwrap();
        std::fs::write(out.join("apa-manifest.json"), r#"{"complete": false}"#).unwrap();
        assert!(matches!(status(&Check::Augment { out: out.clone() }), Status::Partial(_)));
        std::fs::write(out.join("apa-manifest.json"), r#"{"complete": true}"#).unwrap();
        assert_eq!(status(&Check::Augment { out }), Status::Complete);
    }

    fn checkpoint(run: &Path, step: usize, total: usize, stopped: bool) {
        let ck = run.join(crate::rundir::ckpt_name(step));
        std::fs::create_dir_all(&ck).unwrap();
        let st = serde_json::json!({"step": step, "total_steps": total, "optimizer_t": step, "stream": {"epoch": 0, "position": 0, "fingerprint": 0},
            "last_loss": 0.5, "stopped": stopped});
        std::fs::write(ck.join("state.json"), st.to_string()).unwrap();
        std::fs::write(run.join("last"), crate::rundir::ckpt_name(step)).unwrap();
    }

    #[test]
    fn a_run_is_complete_when_its_last_checkpoint_trained_every_step() {
        let d = tempfile::tempdir().unwrap();
        let run = d.path().join("run");
        let c = Check::Train { run: run.clone() };
        assert_eq!(status(&c), Status::Missing);
        std::fs::create_dir_all(&run).unwrap();
        assert!(matches!(status(&c), Status::Partial(_)));
        checkpoint(&run, 10, 20, false);
        assert_eq!(status(&c), Status::Partial("step 10 of 20".into()));
        checkpoint(&run, 20, 20, true);
        assert!(matches!(status(&c), Status::Partial(_)), "a stop's checkpoint is not the end");
        checkpoint(&run, 20, 20, false);
        assert_eq!(status(&c), Status::Complete);
    }

    #[test]
    fn a_dataset_needs_every_task_file() {
        let d = tempfile::tempdir().unwrap();
        let out = d.path().join("data");
        let c = Check::Datagen { out: out.clone(), tasks: "core:1,4".into(), counts: "2,1".into() };
        assert_eq!(status(&c), Status::Missing);
        std::fs::create_dir_all(&out).unwrap();
        match status(&c) {
            Status::Partial(m) => assert!(m.starts_with("2 of 2 tasks short"), "{m}"),
            s => panic!("{s:?}"),
        }
    }
}
