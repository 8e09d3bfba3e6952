//! One writer per output directory: an advisory, exclusive `flock` on `DIR/.vla-lock`, held for
//! the life of the process that writes `DIR` (`vla eval`, `vla select`, `vla datagen`, `vla
//! augment`, `train`).
//!
//! Two writers on one directory would each run the whole job and interleave their records
//! (`episodes.jsonl` with every episode twice) or race on the same temporary names. The lock is
//! taken before any work and released by the kernel when the process ends, however it ends
//! (return, panic, SIGKILL), so a lock file left by a dead process never blocks: only a live
//! holder does. The holder writes its pid into the file, so the refusal names it.
use anyhow::{Context, Result};
use std::fs::{File, OpenOptions, TryLockError};
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

/// The lock file's name inside the output directory.
pub const LOCK_FILE: &str = ".vla-lock";

/// An exclusive hold on an output directory; released when dropped or when the process ends.
#[derive(Debug)]
pub struct OutputLock {
    _file: File,
    path: PathBuf,
}

impl OutputLock {
    /// Locks `dir` (which must exist) for this process, or fails with "DIR is in use by pid N"
    /// when a live process holds it.
    pub fn acquire(dir: &Path) -> Result<Self> {
        let path = dir.join(LOCK_FILE);
        let mut file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .with_context(|| format!("{}: cannot create the lock file {}", dir.display(), path.display()))?;
        match file.try_lock() {
            Ok(()) => {}
            Err(TryLockError::WouldBlock) => {
                let mut text = String::new();
                file.read_to_string(&mut text).ok();
                let holder = match text.trim().parse::<u32>() {
                    Ok(pid) => format!("pid {pid}"),
                    Err(_) => "another process (it has not written its pid yet)".to_string(),
                };
                anyhow::bail!(
                    "{} is in use by {holder} (lock {}); wait for it to finish, stop it, or choose another output directory",
                    dir.display(),
                    path.display()
                );
            }
            Err(TryLockError::Error(e)) => {
                return Err(e).with_context(|| format!("locking {}", path.display()));
            }
        }
        file.set_len(0).with_context(|| format!("writing {}", path.display()))?;
        file.seek(SeekFrom::Start(0)).with_context(|| format!("writing {}", path.display()))?;
        writeln!(file, "{}", std::process::id()).with_context(|| format!("writing {}", path.display()))?;
        file.flush().ok();
        Ok(Self { _file: file, path })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_second_hold_is_refused_until_the_first_is_dropped() {
        let d = tempfile::tempdir().unwrap();
        let first = OutputLock::acquire(d.path()).unwrap();
        // flock locks belong to the open file, so a second open in the same process conflicts
        // like another process would.
        let e = OutputLock::acquire(d.path()).unwrap_err().to_string();
        assert!(e.contains(&format!("is in use by pid {}", std::process::id())), "{e}");
        assert!(e.contains(&d.path().display().to_string()), "{e}");
        drop(first);
        let again = OutputLock::acquire(d.path()).unwrap();
        assert!(again.path().ends_with(LOCK_FILE));
    }

    #[test]
    fn a_lock_file_of_a_dead_process_does_not_block() {
        let d = tempfile::tempdir().unwrap();
        // What a killed holder leaves: the file with its pid, no lock.
        std::fs::write(d.path().join(LOCK_FILE), "999999\n").unwrap();
        let l = OutputLock::acquire(d.path()).unwrap();
        let pid = std::fs::read_to_string(l.path()).unwrap();
        assert_eq!(pid.trim(), std::process::id().to_string());
    }
}
