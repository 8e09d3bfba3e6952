//! The run directory: resolved config, tokenizer, normalization stats, `metrics.jsonl`, and
//! checkpoints `ckpt-<step>/` with a `last` pointer (and a `best` one once `vla select` ran;
//! training never deletes the checkpoint `best` names). Everything is written to a temporary name and
//! renamed, so a killed run never leaves a half-written checkpoint or loses the last good one.
use anyhow::{Context, Result};
use serde::Serialize;
use std::io::Write;
use std::path::{Path, PathBuf};

/// A seeded kill point for the fault-injection tests (`tests/faults.rs`): with
/// `VLA_FAULT_KILL_AT=n` in the environment, the process SIGKILLs itself at its n-th call,
/// the way a power cut or the OOM killer would stop it there. Called at every point where a
/// file is about to become visible (before each rename of [`write_atomic`], between the
/// renames of a checkpoint or an export being published). Without the variable it is a
/// counter increment.
pub fn fault_point(what: &str) {
    use std::sync::atomic::{AtomicUsize, Ordering};
    use std::sync::OnceLock;
    static AT: OnceLock<Option<usize>> = OnceLock::new();
    static SEEN: AtomicUsize = AtomicUsize::new(0);
    let Some(at) = *AT.get_or_init(|| std::env::var("VLA_FAULT_KILL_AT").ok().and_then(|v| v.parse().ok())) else {
        return;
    };
    if SEEN.fetch_add(1, Ordering::SeqCst) + 1 == at {
        eprintln!("fault injection: SIGKILL at write point {at} ({what})");
        // SAFETY: raise only delivers a signal to this process.
        unsafe {
            libc::raise(libc::SIGKILL);
        }
    }
}

/// Writes `bytes` to `path` atomically (temporary file in the same directory, fsync, rename).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let dir = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let tmp = dir.join(format!(".{}.tmp", path.file_name().and_then(|n| n.to_str()).unwrap_or("file")));
    {
        let mut f = std::fs::File::create(&tmp).with_context(|| format!("creating {}", tmp.display()))?;
        f.write_all(bytes).with_context(|| format!("writing {}", tmp.display()))?;
        f.sync_all().ok();
    }
    fault_point(&path.display().to_string());
    std::fs::rename(&tmp, path).with_context(|| format!("renaming {} to {}", tmp.display(), path.display()))
}

pub fn write_json(path: &Path, v: &impl Serialize) -> Result<()> {
    write_atomic(path, &serde_json::to_vec_pretty(v)?)
}

/// The name of checkpoint directory for `step`.
pub fn ckpt_name(step: usize) -> String {
    format!("ckpt-{step:08}")
}

/// The pointer files of a run directory: the newest checkpoint, and the one `vla select` chose.
pub const POINTERS: [&str; 2] = ["last", "best"];

/// Writes pointer file `name` (`last` or `best`) of `run` to name `ckpt-<step>`, atomically.
pub fn write_pointer(run: &Path, name: &str, step: usize) -> Result<()> {
    write_atomic(&run.join(name), ckpt_name(step).as_bytes())
}

/// The checkpoint directory name a pointer file holds, if it exists.
fn pointer_target(f: &Path) -> Option<String> {
    std::fs::read_to_string(f).ok().map(|s| s.trim().to_string()).filter(|s| !s.is_empty())
}

/// Resolves a checkpoint argument: a checkpoint directory, a run directory (its `last`), or a
/// `.../last` or `.../best` pointer file.
pub fn resolve_checkpoint(p: &Path) -> Result<PathBuf> {
    let read_pointer = |f: &Path| -> Result<PathBuf> {
        let name = std::fs::read_to_string(f).with_context(|| format!("reading {}", f.display()))?;
        let dir = f.parent().unwrap_or(Path::new(".")).join(name.trim());
        anyhow::ensure!(dir.is_dir(), "{} points at {}, which does not exist", f.display(), dir.display());
        Ok(dir)
    };
    if p.is_file() && p.file_name().and_then(|n| n.to_str()).is_some_and(|n| POINTERS.contains(&n)) {
        return read_pointer(p);
    }
    if p.join("last").is_file() {
        return read_pointer(&p.join("last"));
    }
    if p.join("model.safetensors").is_file() {
        return Ok(p.to_path_buf());
    }
    anyhow::bail!("{} is neither a checkpoint directory (with model.safetensors), a run directory with a `last` pointer, nor a `last` or `best` file", p.display())
}

/// Publishes a fully written checkpoint directory: `tmp_dir` is renamed to `ckpt-<step>` and
/// `last` is rewritten to point at it. Then `retire` (checkpoints this one makes obsolete: a
/// stop's, `trainer::stop`) is removed, and older checkpoints beyond `keep` are, both except the
/// one `best` points at; `retire` does not count against `keep`.
pub fn publish_checkpoint(run: &Path, tmp_dir: &Path, step: usize, keep: usize, retire: &[PathBuf]) -> Result<PathBuf> {
    let final_dir = run.join(ckpt_name(step));
    if final_dir.exists() {
        std::fs::remove_dir_all(&final_dir).with_context(|| format!("replacing {}", final_dir.display()))?;
    }
    fault_point(&final_dir.display().to_string());
    std::fs::rename(tmp_dir, &final_dir)
        .with_context(|| format!("renaming {} to {}", tmp_dir.display(), final_dir.display()))?;
    write_pointer(run, "last", step)?;
    let best = pointer_target(&run.join("best"));
    let named_best = |p: &Path| best.as_deref().is_some_and(|b| p.file_name().is_some_and(|n| n == b));
    for p in retire.iter().filter(|p| **p != final_dir && !named_best(p)) {
        std::fs::remove_dir_all(p).with_context(|| format!("removing the obsolete checkpoint {}", p.display()))?;
    }
    let mut old: Vec<PathBuf> = std::fs::read_dir(run)?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_dir() && p.file_name().and_then(|n| n.to_str()).is_some_and(|n| n.starts_with("ckpt-")))
        .filter(|p| !named_best(p))
        .collect();
    old.sort();
    while old.len() > keep {
        let p = old.remove(0);
        if p != final_dir {
            std::fs::remove_dir_all(&p).ok();
        }
    }
    Ok(final_dir)
}

/// Appends one JSON object per line to `metrics.jsonl`.
pub struct Metrics {
    file: std::fs::File,
}

impl Metrics {
    /// Opens the metrics file; with `truncate_after_step`, drops lines of steps after it (a resumed
    /// run rewrites what the killed run logged after its last checkpoint).
    pub fn open(path: &Path, truncate_after_step: Option<usize>) -> Result<Self> {
        if let (Some(limit), true) = (truncate_after_step, path.exists()) {
            let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
            let kept: String = text
                .lines()
                .filter(|l| {
                    serde_json::from_str::<serde_json::Value>(l)
                        .ok()
                        .and_then(|v| v.get("step").and_then(|s| s.as_u64()))
                        .is_some_and(|s| s as usize <= limit)
                })
                .map(|l| format!("{l}\n"))
                .collect();
            write_atomic(path, kept.as_bytes())?;
        } else if truncate_after_step.is_none() && path.exists() {
            std::fs::remove_file(path).ok();
        }
        let file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .with_context(|| format!("opening {}", path.display()))?;
        Ok(Self { file })
    }

    pub fn log(&mut self, v: &impl Serialize) -> Result<()> {
        let mut line = serde_json::to_vec(v)?;
        line.push(b'\n');
        self.file.write_all(&line)?;
        self.file.flush()?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn publish_and_resolve() {
        let d = tempfile::tempdir().unwrap();
        for step in [10, 20, 30] {
            let tmp = d.path().join(".tmp-ckpt");
            std::fs::create_dir_all(&tmp).unwrap();
            std::fs::write(tmp.join("model.safetensors"), b"x").unwrap();
            publish_checkpoint(d.path(), &tmp, step, 2, &[]).unwrap();
        }
        let last = resolve_checkpoint(d.path()).unwrap();
        assert!(last.ends_with(ckpt_name(30)));
        assert_eq!(resolve_checkpoint(&d.path().join("last")).unwrap(), last);
        assert!(!d.path().join(ckpt_name(10)).exists());
        assert!(d.path().join(ckpt_name(20)).exists());
        assert!(resolve_checkpoint(&d.path().join("nope")).is_err());
        // `best` resolves like `last`, and training keeps the checkpoint it names.
        write_pointer(d.path(), "best", 20).unwrap();
        assert!(resolve_checkpoint(&d.path().join("best")).unwrap().ends_with(ckpt_name(20)));
        assert_eq!(std::fs::read_to_string(d.path().join("best")).unwrap(), ckpt_name(20), "same format as last");
        for step in [40, 50] {
            let tmp = d.path().join(".tmp-ckpt");
            std::fs::create_dir_all(&tmp).unwrap();
            std::fs::write(tmp.join("model.safetensors"), b"x").unwrap();
            publish_checkpoint(d.path(), &tmp, step, 2, &[]).unwrap();
        }
        assert!(d.path().join(ckpt_name(20)).exists(), "best is kept");
        assert!(!d.path().join(ckpt_name(30)).exists());
        assert!(d.path().join(ckpt_name(40)).exists() && d.path().join(ckpt_name(50)).exists());
        // A pointer at a missing checkpoint says so.
        std::fs::write(d.path().join("best"), ckpt_name(30)).unwrap();
        assert!(resolve_checkpoint(&d.path().join("best")).unwrap_err().to_string().contains("does not exist"));
    }

    #[test]
    fn metrics_truncate_on_resume() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("metrics.jsonl");
        let mut m = Metrics::open(&p, None).unwrap();
        for s in 1..=5 {
            m.log(&serde_json::json!({"step": s})).unwrap();
        }
        drop(m);
        let mut m = Metrics::open(&p, Some(3)).unwrap();
        m.log(&serde_json::json!({"step": 4})).unwrap();
        let lines: Vec<String> = std::fs::read_to_string(&p).unwrap().lines().map(String::from).collect();
        assert_eq!(lines.len(), 4);
        assert!(lines[3].contains("\"step\":4"));
    }
}
