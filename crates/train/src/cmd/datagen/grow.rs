//! Growing a finished task file by more demos: `vla datagen --counts full --out DIR` over a DIR
//! whose task files hold fewer demos (e.g. a copy of an LT-count datagen) makes only the missing
//! demo slots. Without this, an existing task file counted as done whatever its size, so asking
//! for more demos silently kept the old ones.
//!
//! A demo's layout and noise are a function of (--seed, task, slot, attempt) alone
//! ([`super::attempt_seed`]), so slots 0..k of a k-demo file made with the same --seed are the
//! first k demos of a larger datagen. Before anything is written, every stored demo must name a
//! `source_seed` that is its own slot's seed under this --seed (so an official LIBERO file, or
//! one recorded with another --seed, is refused), and the file's wrist and DART settings must be
//! this run's. The file is then unpacked into its part directory (one part per demo, written
//! atomically) and left in place: the run continues as a resumed one, and the merge of all the
//! demos replaces it (atomically) only once every new demo exists, so a killed or given-up run
//! still has the old file.
use super::jobs::check_settings;
use super::{attempt_seed, part_dir, Args};
use anyhow::{bail, Result};
use data::format::{AttrValue, DatasetReader, PartDir};
use data::tasks::Task;

/// Attempts searched for a stored demo's seed: datagen's `--max-attempts` default is 6, and a run
/// with a larger one may have used more.
const MAX_ATTEMPTS_SEARCHED: usize = 1000;

/// The attempt of `slot` whose seed is `seed` under `run_seed`, if any.
pub(super) fn attempt_of(run_seed: u64, task: &Task, slot: usize, seed: u64, max_attempts: usize) -> Option<usize> {
    (0..max_attempts.max(MAX_ATTEMPTS_SEARCHED)).find(|&j| attempt_seed(run_seed, task, slot, j) == seed)
}

/// Checks that the `k` demos of the task file `r` are slots 0..k of this run (see the module
/// docs), then unpacks them into the task's part directory (parts already there are kept).
pub(super) fn unpack_for_growth(a: &Args, task: &Task, r: &DatasetReader, want: usize) -> Result<()> {
    let (file, k) = (r.path(), r.num_demos());
    for i in 0..k {
        let seed = match r.demo_extra(i)?.get("source_seed") {
            Some(AttrValue::Int(s)) => *s as u64,
            _ => bail!(
                "{}: data/demo_{i} has no `source_seed` (it was not recorded by `vla datagen`), so the file \
                 cannot be grown from {k} to {want} demos; write the new demos to another --out",
                file.display()
            ),
        };
        if attempt_of(a.seed, task, i, seed, a.max_attempts).is_none() {
            bail!(
                "{}: data/demo_{i} (source_seed {seed}) is not demo slot {i} of --seed {}, so growing the file to \
                 {want} demos would mix two datagens; rerun with the --seed it was recorded with, or another --out",
                file.display(),
                a.seed
            );
        }
    }
    check_settings(r, file, a)?;
    let parts = PartDir::create(part_dir(&a.out, task))?;
    for i in 0..k {
        if !parts.is_finished(i) {
            parts.write_copy(i, r, i)?;
        }
    }
    tracing::info!("{}: {k} demos unpacked into {}, growing to {want}", file.display(), parts.dir().display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_stored_seed_is_found_at_its_slot_and_attempt_only() {
        let task = &data::tasks::core_by_index(4).unwrap().task;
        let s = attempt_seed(11, task, 3, 2);
        assert_eq!(attempt_of(11, task, 3, s, 6), Some(2));
        assert_eq!(attempt_of(11, task, 4, s, 6), None, "another slot");
        assert_eq!(attempt_of(12, task, 3, s, 6), None, "another --seed");
        let late = attempt_seed(11, task, 0, 40);
        assert_eq!(attempt_of(11, task, 0, late, 6), Some(40), "a run with a larger --max-attempts");
    }
}
