//! Stopping a run without losing its progress: SIGINT (Ctrl-C) or SIGTERM (`kill`, a scheduler's
//! preemption) asks the training loop to finish the current step, write a checkpoint there and
//! exit, so `--resume` continues from that exact step; a second signal ends the process at once.
//! A stop's checkpoint lies off the `train.checkpoint_every` grid, so the resumed run removes it
//! when it publishes its next regular checkpoint: the checkpoints a run keeps (what
//! `vla select --last N` chooses from) are the same with or without stops.
use super::checkpoint::{read_json, TrainState};
use signal_hook::consts::{SIGINT, SIGTERM};
use signal_hook::SigId;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// The stop flag, set by SIGINT or SIGTERM while this value lives (its handlers are removed on
/// drop, so a program that goes on after training gets the default behaviour back).
pub struct StopRequest {
    flag: Arc<AtomicBool>,
    ids: Vec<SigId>,
}

impl StopRequest {
    pub fn install() -> std::io::Result<Self> {
        let flag = Arc::new(AtomicBool::new(false));
        let mut ids = Vec::new();
        for sig in [SIGINT, SIGTERM] {
            // Registered first, so it sees the flag as the previous signal left it: a second
            // signal, with a stop already pending, exits at once.
            ids.push(signal_hook::flag::register_conditional_shutdown(sig, 128 + sig, Arc::clone(&flag))?);
            ids.push(signal_hook::flag::register(sig, Arc::clone(&flag))?);
        }
        Ok(Self { flag, ids })
    }

    pub fn requested(&self) -> bool {
        self.flag.load(Ordering::Relaxed)
    }
}

impl Drop for StopRequest {
    fn drop(&mut self) {
        for id in self.ids.drain(..) {
            signal_hook::low_level::unregister(id);
        }
    }
}

/// The checkpoints of `run` written by a stop before `step`: what a regular checkpoint at `step`
/// makes obsolete (`rundir::publish_checkpoint` keeps the one `best` names).
pub fn obsolete_stop_checkpoints(run: &Path, step: usize) -> Vec<PathBuf> {
    let Ok(entries) = std::fs::read_dir(run) else { return Vec::new() };
    let mut v: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            let name = p.file_name().and_then(|n| n.to_str()).unwrap_or("");
            name.starts_with("ckpt-")
        })
        .filter(|p| read_json::<TrainState>(&p.join("state.json")).is_ok_and(|st| st.stopped && st.step < step))
        .collect();
    v.sort();
    v
}

#[cfg(test)]
mod tests {
    use super::*;
    use data::stream::StreamState;

    fn ckpt(run: &Path, step: usize, stopped: bool) {
        let d = run.join(crate::rundir::ckpt_name(step));
        std::fs::create_dir_all(&d).unwrap();
        let st = TrainState {
            step,
            total_steps: 100,
            optimizer_t: step as u64,
            stream: StreamState { epoch: 0, position: step, fingerprint: 0 },
            last_loss: 1.0,
            stopped,
            weights_sha256: None,
        };
        crate::rundir::write_json(&d.join("state.json"), &st).unwrap();
    }

    #[test]
    fn only_earlier_stop_checkpoints_are_retired_and_best_is_kept() {
        let d = tempfile::tempdir().unwrap();
        ckpt(d.path(), 40, false);
        ckpt(d.path(), 57, true);
        ckpt(d.path(), 63, true);
        ckpt(d.path(), 93, true);
        std::fs::create_dir_all(d.path().join("ckpt-00000070")).unwrap(); // no state.json: left alone
        let names = |v: Vec<PathBuf>| -> Vec<String> {
            v.iter().map(|p| p.file_name().unwrap().to_string_lossy().into_owned()).collect()
        };
        assert_eq!(names(obsolete_stop_checkpoints(d.path(), 80)), ["ckpt-00000057", "ckpt-00000063"]);
        assert!(obsolete_stop_checkpoints(&d.path().join("absent"), 80).is_empty());
        // Retired at a regular checkpoint, except the one `best` names.
        std::fs::write(d.path().join("best"), "ckpt-00000057").unwrap();
        let tmp = d.path().join(".tmp");
        std::fs::create_dir_all(&tmp).unwrap();
        let retire = obsolete_stop_checkpoints(d.path(), 80);
        crate::rundir::publish_checkpoint(d.path(), &tmp, 80, 10, &retire).unwrap();
        assert!(d.path().join("ckpt-00000057").exists(), "best is kept");
        assert!(!d.path().join("ckpt-00000063").exists());
        assert!(d.path().join("ckpt-00000093").exists(), "a later stop's is not obsolete");
        // A state.json from before the field existed reads as a regular checkpoint.
        let old = r#"{"step":5,"total_steps":9,"optimizer_t":5,"stream":{"epoch":0,"position":5,"fingerprint":0},"last_loss":1.0}"#;
        assert!(!serde_json::from_str::<TrainState>(old).unwrap().stopped);
    }

    #[test]
    fn the_flag_starts_clear_and_handlers_come_and_go() {
        let a = StopRequest::install().unwrap();
        assert!(!a.requested());
        drop(a);
        let b = StopRequest::install().unwrap();
        assert!(!b.requested());
    }
}
