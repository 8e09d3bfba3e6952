//! Output directories are owned: each program writes only into a directory it made itself, or
//! an empty or new one, and replaces only what it made.
//!
//! A program marks the directory it writes with `.vla-output` (its kind: export, run,
//! evaluation, selection, dataset, augment output). Before writing it [`claim`]s the
//! directory: a new or empty directory is marked; one marked with the same kind is continued;
//! anything else (another program's output, a directory the user made and filled, a regular
//! file) is refused, with or without `--force`. Outputs written before the marker existed are
//! recognised by the files each program always writes (an export's `provenance.json`, a run's
//! `config.toml` with `last` or `metrics.jsonl`, an evaluation's `eval_config.json`, ...).
//! The claim also takes the directory's [`OutputLock`], so a second writer is refused too.
use crate::outlock::{OutputLock, LOCK_FILE};
use anyhow::{bail, Context, Result};
use std::path::Path;

/// The marker file's name inside an output directory.
pub const MARKER: &str = ".vla-output";

/// What made an output directory.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// `vla export`: a policy directory to ship.
    Export,
    /// `train`: a run directory (`train.out`).
    Run,
    /// `vla eval --out`.
    Evaluation,
    /// `vla select`: `RUN/selection/`.
    Selection,
    /// `vla datagen --out`.
    Dataset,
    /// `vla augment`: the APA output directory.
    Augment,
}

impl Kind {
    pub const ALL: [Kind; 6] =
        [Kind::Export, Kind::Run, Kind::Evaluation, Kind::Selection, Kind::Dataset, Kind::Augment];

    /// The word in the marker file.
    pub fn word(self) -> &'static str {
        match self {
            Kind::Export => "export",
            Kind::Run => "run",
            Kind::Evaluation => "evaluation",
            Kind::Selection => "selection",
            Kind::Dataset => "dataset",
            Kind::Augment => "augment",
        }
    }

    /// How messages name it.
    pub fn describe(self) -> &'static str {
        match self {
            Kind::Export => "a policy export (vla export)",
            Kind::Run => "a training run (train)",
            Kind::Evaluation => "an evaluation (vla eval)",
            Kind::Selection => "a checkpoint selection (vla select)",
            Kind::Dataset => "a demonstration dataset (vla datagen)",
            Kind::Augment => "an APA augmentation output (vla augment)",
        }
    }

    fn from_word(w: &str) -> Option<Kind> {
        Kind::ALL.into_iter().find(|k| k.word() == w)
    }

    /// Whether `dir` holds the files this kind always writes (outputs made before the marker).
    fn written_by(self, dir: &Path) -> bool {
        let has = |f: &str| dir.join(f).exists();
        match self {
            Kind::Export => has("provenance.json") && has("model.safetensors"),
            Kind::Run => has("config.toml") && (has("last") || has("metrics.jsonl")),
            Kind::Evaluation => has("eval_config.json") || has("episodes.jsonl"),
            Kind::Selection => {
                entries(dir).iter().any(|n| n.starts_with("ckpt-") && dir.join(n).join("eval_config.json").is_file())
            }
            Kind::Dataset => {
                has(".parts") || has("datagen-last-run.json") || entries(dir).iter().any(|n| n.ends_with("_demo.hdf5"))
            }
            Kind::Augment => has("apa-manifest.json"),
        }
    }
}

/// Names in `dir`, except the marker and the lock file (an empty output holds only those).
fn entries(dir: &Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .map(|it| {
            it.flatten()
                .filter_map(|e| e.file_name().to_str().map(String::from))
                .filter(|n| n != MARKER && n != LOCK_FILE)
                .collect()
        })
        .unwrap_or_default()
}

/// What made `dir`: its marker, else the files a kind always writes; `None` for a directory
/// no program of ours made (or a missing one).
pub fn kind_of(dir: &Path) -> Option<Kind> {
    if let Ok(text) = std::fs::read_to_string(dir.join(MARKER)) {
        if let Some(k) = Kind::from_word(text.trim()) {
            return Some(k);
        }
    }
    Kind::ALL.into_iter().find(|k| k.written_by(dir))
}

/// Checks, without writing anything, that `kind` may write into `dir`: it is missing, empty,
/// or `kind`'s own output. `flag` names the option or key that chose it (`--out`, `train.out`).
pub fn check(dir: &Path, kind: Kind, flag: &str) -> Result<()> {
    if !dir.exists() {
        return Ok(());
    }
    if !dir.is_dir() {
        bail!("{flag} {} is a file, not a directory; choose another {flag}", dir.display());
    }
    let marked = std::fs::read_to_string(dir.join(MARKER)).ok().and_then(|t| Kind::from_word(t.trim()));
    match marked.or_else(|| kind_of(dir)) {
        Some(k) if k == kind => Ok(()),
        Some(k) => bail!(
            "{flag} {} holds {}, not {}; it is left as it is: choose another {flag}",
            dir.display(),
            k.describe(),
            kind.describe()
        ),
        None if entries(dir).is_empty() => Ok(()),
        None => bail!(
            "{flag} {} is not empty and was not made by {} (no {MARKER} marker, none of its files); \
             nothing is written into a directory this program does not own: choose a new or empty {flag}",
            dir.display(),
            kind.describe()
        ),
    }
}

/// Claims `dir` for `kind` ([`check`]), creating it when missing, takes its [`OutputLock`] and
/// writes the marker. Hold the returned lock for as long as the program writes `dir`.
pub fn claim(dir: &Path, kind: Kind, flag: &str) -> Result<OutputLock> {
    check(dir, kind, flag)?;
    std::fs::create_dir_all(dir).with_context(|| format!("creating {flag} {}", dir.display()))?;
    let lock = OutputLock::acquire(dir)?;
    // Checked again under the lock: another writer may have filled it in between.
    check(dir, kind, flag)?;
    mark(dir, kind)?;
    Ok(lock)
}

/// Writes `dir`'s marker (atomically) unless it already says `kind`.
pub fn mark(dir: &Path, kind: Kind) -> Result<()> {
    let p = dir.join(MARKER);
    if std::fs::read_to_string(&p).ok().as_deref().map(str::trim) == Some(kind.word()) {
        return Ok(());
    }
    crate::rundir::write_atomic(&p, format!("{}\n", kind.word()).as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn new_empty_and_own_directories_are_claimed_others_refused() {
        let d = tempfile::tempdir().unwrap();
        let new = d.path().join("new");
        drop(claim(&new, Kind::Evaluation, "--out").unwrap());
        assert_eq!(kind_of(&new), Some(Kind::Evaluation));
        drop(claim(&new, Kind::Evaluation, "--out").unwrap());
        let e = claim(&new, Kind::Run, "train.out").unwrap_err().to_string();
        assert!(e.contains("holds an evaluation (vla eval), not a training run"), "{e}");

        let empty = d.path().join("empty");
        std::fs::create_dir(&empty).unwrap();
        drop(claim(&empty, Kind::Dataset, "--out").unwrap());

        let mine = d.path().join("mine");
        std::fs::create_dir(&mine).unwrap();
        std::fs::write(mine.join("notes.txt"), "keep").unwrap();
        let e = claim(&mine, Kind::Evaluation, "--out").unwrap_err().to_string();
        assert!(e.contains("is not empty and was not made by an evaluation"), "{e}");
        assert!(!mine.join(MARKER).exists() && !mine.join(LOCK_FILE).exists(), "nothing written into it");

        let file = d.path().join("afile");
        std::fs::write(&file, "x").unwrap();
        assert!(claim(&file, Kind::Export, "--out").unwrap_err().to_string().contains("is a file"));
    }

    #[test]
    fn outputs_made_before_the_marker_are_recognised() {
        let d = tempfile::tempdir().unwrap();
        let run = d.path().join("run");
        std::fs::create_dir(&run).unwrap();
        std::fs::write(run.join("config.toml"), "").unwrap();
        std::fs::write(run.join("last"), "ckpt-00000004").unwrap();
        assert_eq!(kind_of(&run), Some(Kind::Run));
        drop(claim(&run, Kind::Run, "train.out").unwrap());
        assert!(claim(&run, Kind::Evaluation, "--out").is_err());

        let export = d.path().join("export");
        std::fs::create_dir(&export).unwrap();
        std::fs::write(export.join("provenance.json"), "{}").unwrap();
        std::fs::write(export.join("model.safetensors"), "").unwrap();
        assert_eq!(kind_of(&export), Some(Kind::Export));

        let data = d.path().join("data");
        std::fs::create_dir(&data).unwrap();
        std::fs::write(data.join("KITCHEN_SCENE3_demo.hdf5"), "").unwrap();
        assert_eq!(kind_of(&data), Some(Kind::Dataset));
        assert_eq!(kind_of(d.path()), None);
    }
}
