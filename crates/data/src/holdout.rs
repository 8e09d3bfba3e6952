//! Validation hold-out (`data.val_demos`): a seeded few demos of every task's selection are
//! taken out of the training set, so the trainer can log a validation loss on demonstrations it
//! never trains on and a user sees over-fitting.
//!
//! The held-out demos come out of the selection [`crate::construct::select_demos`] made (the
//! FULL / LT subset), so `val_demos = 0` leaves every run exactly as before, and with
//! `val_demos = v` a task that keeps n demos trains on n - v of them. Which demos are held out
//! depends only on `data.subset_seed` and the task id (its own ChaCha8 stream, like the subset
//! itself), not on `train.seed`: replicate runs with other training seeds hold out the same
//! demos, and reruns always do. The spec records them (`val_demos` per task in
//! `dataset_spec.json`).
//!
//! The validation frames are a fixed, deterministic subset of the held-out demos' frames
//! ([`validation_frames`]): every k-th frame of their concatenation, with k chosen so that at
//! most a given number of frames are scored, so a validation pass costs seconds.
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::construct::DatasetSpec;
use crate::error::{DataError, Result};
use crate::hash::{fnv1a_str, Fnv1a};

/// The ChaCha8 seed of the hold-out draw, derived from `data.subset_seed` (FNV-1a of a tag and
/// the seed, so it differs from the subset draw's own generator).
pub fn holdout_seed(subset_seed: u64) -> u64 {
    Fnv1a::default().str("val_demos").u64(subset_seed).finish()
}

/// Moves `val_demos` seeded demos of every task of `spec` (a fresh selection, nothing held out
/// yet) from `demos` to `val_demos` (both stay in file order). A task that keeps fewer than `val_demos + 1` demos is an error naming
/// it, since it would have nothing left to train on. `val_demos = 0` returns the spec unchanged.
/// Head / tail flags are kept: every task loses the same number of demos, so the ranking by
/// count (and its tie-breaking) does not change.
pub fn hold_out(mut spec: DatasetSpec, val_demos: usize, subset_seed: u64) -> Result<DatasetSpec> {
    if val_demos == 0 {
        return Ok(spec);
    }
    for t in &mut spec.tasks {
        if !t.val_demos.is_empty() {
            return Err(DataError::InvalidParameter {
                name: "dataset spec",
                value: t.task.clone(),
                reason: "already holds demos out for validation".into(),
            });
        }
        let n = t.demos.len();
        if n < val_demos + 1 {
            return Err(DataError::InvalidParameter {
                name: "data.val_demos",
                value: val_demos.to_string(),
                reason: format!(
                    "task '{}' keeps {n} demonstrations, so holding out {val_demos} for validation leaves {} to train on; \
                     it needs at least {} (lower data.val_demos or keep more demos of it in data.counts)",
                    t.task,
                    n.saturating_sub(val_demos),
                    val_demos + 1
                ),
            });
        }
        let all = std::mem::take(&mut t.demos);
        let mut rng = ChaCha8Rng::seed_from_u64(holdout_seed(subset_seed));
        rng.set_stream(fnv1a_str(&t.task));
        let mut held = rand::seq::index::sample(&mut rng, n, val_demos).into_vec();
        held.sort_unstable();
        for (i, d) in all.into_iter().enumerate() {
            if held.binary_search(&i).is_ok() {
                t.val_demos.push(d);
            } else {
                t.demos.push(d);
            }
        }
    }
    Ok(spec)
}

/// The validation frames of demos of lengths `lens`: (demo index, frame) for every k-th frame
/// of their concatenation (starting at frame 0 of the first demo), k = ceil(total / max_frames),
/// so at most `max_frames` frames, spread evenly over the demos. Pure function.
pub fn validation_frames(lens: &[usize], max_frames: usize) -> Vec<(usize, usize)> {
    let total: usize = lens.iter().sum();
    if total == 0 || max_frames == 0 {
        return Vec::new();
    }
    let k = total.div_ceil(max_frames);
    let mut out = Vec::with_capacity(total.div_ceil(k));
    let mut start = 0usize;
    for (d, &len) in lens.iter().enumerate() {
        // First multiple of k at or after this demo's start.
        let mut g = start.div_ceil(k) * k;
        while g < start + len {
            out.push((d, g - start));
            g += k;
        }
        start += len;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::construct::{select_demos, AvailableDemos};
    use crate::task_set::DemoCount;

    fn spec(counts: &[usize]) -> DatasetSpec {
        let av: Vec<AvailableDemos> = counts
            .iter()
            .enumerate()
            .map(|(i, &n)| AvailableDemos {
                task: format!("s/t{i}"),
                demos: (0..n).map(|j| format!("demo_{j}")).collect(),
            })
            .collect();
        select_demos(&av, &vec![DemoCount::All; counts.len()], 3).unwrap()
    }

    #[test]
    fn hold_out_moves_a_seeded_disjoint_subset_per_task() {
        let s = spec(&[10, 6, 4]);
        assert_eq!(hold_out(s.clone(), 0, 3).unwrap(), s);
        let h = hold_out(s.clone(), 2, 3).unwrap();
        for (t, orig) in h.tasks.iter().zip(&s.tasks) {
            assert_eq!(t.val_demos.len(), 2);
            assert_eq!(t.demos.len(), orig.demos.len() - 2);
            assert!(t.val_demos.iter().all(|d| orig.demos.contains(d) && !t.demos.contains(d)));
            let num = |v: &[String]| v.iter().map(|d| d[5..].parse::<usize>().unwrap()).collect::<Vec<_>>();
            assert!(num(&t.demos).windows(2).all(|w| w[0] < w[1]) && num(&t.val_demos).windows(2).all(|w| w[0] < w[1]));
            assert_eq!(t.head, orig.head);
        }
        // Same seed, same demos; the seed matters; a task's draw ignores the other tasks.
        assert_eq!(hold_out(s.clone(), 2, 3).unwrap(), h);
        let seeds: Vec<_> =
            (0..8).map(|seed| hold_out(s.clone(), 2, seed).unwrap().tasks[0].val_demos.clone()).collect();
        assert!(seeds.iter().any(|v| *v != seeds[0]), "the seed changes nothing: {seeds:?}");
        let mut alone = s.clone();
        alone.tasks.remove(0);
        assert_eq!(hold_out(alone, 2, 3).unwrap().tasks[0], h.tasks[1]);
        assert!(hold_out(h.clone(), 1, 3).is_err(), "held out twice");
    }

    #[test]
    fn too_few_demos_names_the_task_and_the_numbers() {
        let msg = hold_out(spec(&[10, 3]), 3, 0).unwrap_err().to_string();
        assert!(
            msg.contains("data.val_demos")
                && msg.contains("s/t1")
                && msg.contains("keeps 3")
                && msg.contains("at least 4"),
            "{msg}"
        );
        assert!(hold_out(spec(&[10, 3]), 2, 0).is_ok());
    }

    #[test]
    fn held_out_spec_round_trips_and_an_empty_hold_out_is_not_written() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("dataset_spec.json");
        let plain = spec(&[5]);
        plain.save(&path).unwrap();
        assert!(!std::fs::read_to_string(&path).unwrap().contains("val_demos"));
        let h = hold_out(plain, 1, 0).unwrap();
        h.save(&path).unwrap();
        assert!(std::fs::read_to_string(&path).unwrap().contains("val_demos"));
        assert_eq!(DatasetSpec::load(&path).unwrap(), h);
        let mut dup = h.clone();
        dup.tasks[0].val_demos[0] = dup.tasks[0].demos[0].clone();
        dup.save(&path).unwrap();
        assert!(DatasetSpec::load(&path).unwrap_err().to_string().contains("kept twice"));
    }

    #[test]
    fn validation_frames_are_every_kth_frame_capped() {
        assert_eq!(validation_frames(&[3, 2], 10), vec![(0, 0), (0, 1), (0, 2), (1, 0), (1, 1)]);
        // total 10, at most 4 -> k = 3: global 0, 3, 6, 9.
        assert_eq!(validation_frames(&[4, 6], 4), vec![(0, 0), (0, 3), (1, 2), (1, 5)]);
        let f = validation_frames(&[100, 57, 230], 64);
        assert_eq!(f.len(), 387usize.div_ceil(7), "k = ceil(387 / 64) = 7");
        assert!((0..3).all(|d| f.iter().any(|&(x, _)| x == d)));
        assert!(validation_frames(&[], 5).is_empty() && validation_frames(&[4], 0).is_empty());
    }
}
