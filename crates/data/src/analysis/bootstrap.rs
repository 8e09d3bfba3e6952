//! Intervals that cover both sources of variance in a verdict: which policy a training run
//! produced (its seed, its demo draw) and which episodes the evaluation happened to run.
//!
//! Two trainings of one recipe can differ by tens of points on a single tail task, so an
//! interval over the evaluation episodes of one trained policy says nothing about the recipe.
//! The two-level (hierarchical) bootstrap resamples both levels: each replicate draws the
//! condition's training seeds with replacement, then, within each drawn seed, every task's
//! episodes with replacement (a multinomial draw from its success / approach-failure /
//! execution-failure counts), and pools the draws per task. A statistic computed on many such
//! replicates gives a percentile interval. With one seed per condition it is the ordinary
//! episode bootstrap, and the interval is only as wide as the episodes make it.
//!
//! Counts are per task, so the statistics of the paper (a group's success, Eq. 6's geometric
//! mean of per-task relative risks, APA − LT) are computed on the replicate exactly as on the
//! data. A replicate on which the statistic is undefined (a group with no success under FULL)
//! is dropped and counted.
use super::stats::PhaseCounts;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// One condition's evaluations: `seeds[s][t]` holds training seed `s`'s counts on task `t`
/// (the same task order for every seed and every condition of one statistic).
pub type SeedTable = Vec<Vec<PhaseCounts>>;

/// A statistic's point estimate, its 95% percentile interval and how many replicates defined it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    pub value: f64,
    pub lo: f64,
    pub hi: f64,
    /// Replicates on which the statistic was defined, of `replicates`.
    pub defined: usize,
    pub replicates: usize,
}

/// Replicates per interval: percentile bounds at 2.5 % and 97.5 % move by well under a point
/// between two draws of this size on the counts of a 500-episode evaluation.
pub const REPLICATES: usize = 2000;

/// Per task, the counts of every seed summed: the data a point estimate pools.
pub fn pooled(table: &[Vec<PhaseCounts>]) -> Vec<PhaseCounts> {
    let tasks = table.first().map_or(0, |s| s.len());
    (0..tasks)
        .map(|t| {
            let mut c = PhaseCounts::default();
            for s in table {
                c.n_appr += s[t].n_appr;
                c.n_exec += s[t].n_exec;
                c.n_succ += s[t].n_succ;
            }
            c
        })
        .collect()
}

/// A multinomial redraw of `c.total()` episodes from `c`'s outcome frequencies.
fn redraw(c: &PhaseCounts, rng: &mut impl Rng) -> PhaseCounts {
    let n = c.total();
    let mut out = PhaseCounts::default();
    for _ in 0..n {
        let k = rng.random_range(0..n);
        if k < c.n_appr {
            out.n_appr += 1;
        } else if k < c.n_appr + c.n_exec {
            out.n_exec += 1;
        } else {
            out.n_succ += 1;
        }
    }
    out
}

/// One two-level replicate of a condition: seeds drawn with replacement, then every drawn seed's
/// episodes of each task, pooled per task.
pub fn resample(table: &[Vec<PhaseCounts>], rng: &mut impl Rng) -> Vec<PhaseCounts> {
    let drawn: SeedTable = (0..table.len())
        .map(|_| {
            let s = &table[rng.random_range(0..table.len())];
            s.iter().map(|c| redraw(c, rng)).collect()
        })
        .collect();
    pooled(&drawn)
}

/// The 2.5 % and 97.5 % percentiles of `v` (sorted in place); `None` when empty.
pub fn percentile_95(v: &mut [f64]) -> Option<(f64, f64)> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let at = |q: f64| {
        let x = q * (v.len() - 1) as f64;
        let (i, f) = (x.floor() as usize, x - x.floor());
        v[i] + f * (v[(i + 1).min(v.len() - 1)] - v[i])
    };
    Some((at(0.025), at(0.975)))
}

/// `stat` over the conditions' pooled counts, with its two-level bootstrap interval
/// (`replicates` draws from a fixed `seed`, so a report is reproducible). `None` when the
/// statistic is undefined on the data itself or on every replicate, or a condition has no seed.
pub fn two_level<F>(conditions: &[&SeedTable], stat: F, replicates: usize, seed: u64) -> Option<Estimate>
where
    F: Fn(&[Vec<PhaseCounts>]) -> Option<f64>,
{
    if conditions.iter().any(|c| c.is_empty()) {
        return None;
    }
    let value = stat(&conditions.iter().map(|c| pooled(c)).collect::<Vec<_>>())?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut v = Vec::with_capacity(replicates);
    for _ in 0..replicates {
        let rep: Vec<Vec<PhaseCounts>> = conditions.iter().map(|c| resample(c, &mut rng)).collect();
        if let Some(x) = stat(&rep).filter(|x| x.is_finite()) {
            v.push(x);
        }
    }
    let defined = v.len();
    let (lo, hi) = percentile_95(&mut v)?;
    Some(Estimate { value, lo: lo.min(value), hi: hi.max(value), defined, replicates })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn c(a: usize, e: usize, s: usize) -> PhaseCounts {
        PhaseCounts { n_appr: a, n_exec: e, n_succ: s }
    }

    fn success(t: &[PhaseCounts]) -> Option<f64> {
        let p = pooled(&[t.to_vec()]);
        let (s, n) = p.iter().fold((0, 0), |(s, n), c| (s + c.n_succ, n + c.total()));
        (n > 0).then(|| s as f64 / n as f64)
    }

    #[test]
    fn a_replicate_keeps_every_tasks_episode_count() {
        let table = vec![vec![c(3, 2, 45), c(0, 0, 50)], vec![c(10, 5, 35), c(1, 1, 48)]];
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for _ in 0..20 {
            let r = resample(&table, &mut rng);
            assert_eq!(r.iter().map(|c| c.total()).collect::<Vec<_>>(), vec![100, 100]);
        }
        assert_eq!(pooled(&table), vec![c(13, 7, 80), c(1, 1, 98)]);
    }

    #[test]
    fn outcomes_a_task_never_had_are_never_drawn() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        for _ in 0..50 {
            assert_eq!(redraw(&c(0, 7, 0), &mut rng), c(0, 7, 0));
            assert_eq!(redraw(&c(0, 0, 0), &mut rng), c(0, 0, 0));
            assert_eq!(redraw(&c(4, 0, 6), &mut rng).n_exec, 0);
        }
    }

    #[test]
    fn seeds_that_disagree_widen_the_interval() {
        // Same pooled counts (100 of 200 successes on one task): one condition from two seeds
        // that agree, the other from two that disagree by 60 points.
        let agree: SeedTable = vec![vec![c(25, 25, 50)], vec![c(25, 25, 50)]];
        let disagree: SeedTable = vec![vec![c(5, 15, 80)], vec![c(45, 35, 20)]];
        let stat = |t: &[Vec<PhaseCounts>]| success(&t[0]);
        let a = two_level(&[&agree], stat, REPLICATES, 7).unwrap();
        let d = two_level(&[&disagree], stat, REPLICATES, 7).unwrap();
        assert!((a.value - 0.5).abs() < 1e-12 && (d.value - 0.5).abs() < 1e-12);
        assert!(a.hi - a.lo < 0.16, "{a:?}");
        assert!(d.hi - d.lo > 0.45, "{d:?}");
        assert_eq!((a.defined, a.replicates), (REPLICATES, REPLICATES));
    }

    #[test]
    fn one_seed_gives_the_episode_interval() {
        // 40 of 50: the Wilson interval is 67.0–88.8 %; the percentile bootstrap is close to it.
        let t: SeedTable = vec![vec![c(4, 6, 40)]];
        let e = two_level(&[&t], |x| success(&x[0]), REPLICATES, 3).unwrap();
        assert!((e.value - 0.8).abs() < 1e-12);
        assert!((0.66..0.72).contains(&e.lo) && (0.87..0.92).contains(&e.hi), "{e:?}");
    }

    #[test]
    fn undefined_statistics_and_empty_conditions_give_none() {
        let t: SeedTable = vec![vec![c(0, 0, 10)]];
        assert!(two_level(&[&t], |_| None, 10, 0).is_none());
        assert!(two_level(&[&SeedTable::new()], |_| Some(1.0), 10, 0).is_none());
        assert_eq!(percentile_95(&mut []), None);
        let mut v = vec![3.0, 1.0, 2.0];
        assert_eq!(percentile_95(&mut v), Some((1.05, 2.95)));
    }
}
