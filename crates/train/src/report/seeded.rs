//! The verdicts' statistics over every training seed of each condition (paper §III-D, §V-A):
//! each condition's evaluations as per-task phase counts aligned on one task list, and the
//! statistics of the findings computed on such counts, so that the two-level bootstrap of
//! `data::analysis::bootstrap` can recompute them on every replicate exactly as on the data.
use super::Run;
use data::analysis::bootstrap::{self, Estimate, SeedTable};
use data::analysis::groups::Group;
use data::analysis::stats::{geometric_mean, relative_risk, Phase, PhaseCounts};

/// The conditions of one finding on their common tasks: `tables[c][seed][task]`.
#[derive(Debug, Clone)]
pub struct Frame {
    pub labels: Vec<String>,
    pub groups: Vec<Group>,
    pub tables: Vec<SeedTable>,
}

/// The tasks of `runs[0]`'s first evaluation that every evaluation of every run has (matched by
/// their clean id, so a perturbed evaluation lines up with its clean reference); `None` when
/// they share no task.
pub fn frame(runs: &[&Run]) -> Option<Frame> {
    let first = &runs.first()?.summary;
    let mut labels = Vec::new();
    let mut groups = Vec::new();
    let mut tables: Vec<SeedTable> = runs.iter().map(|r| vec![Vec::new(); r.seeds.len()]).collect();
    'task: for t in &first.tasks {
        let mut cells = Vec::new();
        for r in runs {
            let mut per_seed = Vec::new();
            for (_, s) in &r.seeds {
                match s.tasks.iter().find(|x| x.clean_id() == t.clean_id()) {
                    Some(x) => per_seed.push(x.counts),
                    None => continue 'task,
                }
            }
            cells.push(per_seed);
        }
        labels.push(t.label.clone());
        groups.push(t.group);
        for (table, per_seed) in tables.iter_mut().zip(cells) {
            for (seed, c) in table.iter_mut().zip(per_seed) {
                seed.push(c);
            }
        }
    }
    (!labels.is_empty()).then_some(Frame { labels, groups, tables })
}

/// The frame of the runs named `names` (in that order); `None` when one was not given or they
/// share no task.
pub fn frame_of(runs: &super::Runs, names: &[&str]) -> Option<Frame> {
    let rs: Option<Vec<&Run>> = names.iter().map(|n| runs.get(n)).collect();
    frame(&rs?)
}

/// Counts of the tasks in `g` (`None`: all) summed.
pub fn group_counts(counts: &[PhaseCounts], groups: &[Group], g: Option<Group>) -> PhaseCounts {
    let mut c = PhaseCounts::default();
    for (x, _) in counts.iter().zip(groups).filter(|(_, &gr)| g.is_none_or(|g| gr == g)) {
        c.n_appr += x.n_appr;
        c.n_exec += x.n_exec;
        c.n_succ += x.n_succ;
    }
    c
}

/// A group's success rate.
pub fn success(counts: &[PhaseCounts], groups: &[Group], g: Option<Group>) -> Option<f64> {
    group_counts(counts, groups, g).success_rate()
}

/// Fig. 1's degradation 1 − success(LT) / success(FULL) of a group; undefined without a
/// success under FULL.
pub fn degradation(lt: &[PhaseCounts], full: &[PhaseCounts], groups: &[Group], g: Group) -> Option<f64> {
    let (l, f) = (success(lt, groups, Some(g))?, success(full, groups, Some(g))?);
    (f > 0.0).then(|| 1.0 - l / f)
}

/// Eq. 6: the geometric mean over the tail tasks of the per-task relative risk of `phase`
/// (Eq. 5, Haldane–Anscombe corrected where a count is zero, as `vla compare` computes it).
pub fn tail_rr(exposed: &[PhaseCounts], reference: &[PhaseCounts], groups: &[Group], phase: Phase) -> Option<f64> {
    let v: Vec<f64> = exposed
        .iter()
        .zip(reference)
        .zip(groups)
        .filter(|(_, &g)| g == Group::Tail)
        .filter_map(|((e, r), _)| relative_risk(e, r, phase).map(|x| x.rr))
        .collect();
    geometric_mean(&v)
}

/// True when no evaluation of any condition has a failure of `phase` on the tail tasks: the
/// relative risk of that phase then has nothing to measure (the premise of the finding is absent).
pub fn no_tail_failures(f: &Frame, phase: Phase) -> bool {
    f.tables.iter().flatten().all(|seed| {
        seed.iter().zip(&f.groups).filter(|(_, &g)| g == Group::Tail).all(|(c, _)| match phase {
            Phase::Approach => c.n_appr == 0,
            Phase::Execution => c.n_exec == 0,
        })
    })
}

/// `stat` (over the frame's conditions' counts) with its two-level interval. The bootstrap's
/// seed is fixed, so a report reads the same every time it is made from the same records.
pub fn estimate<F>(f: &Frame, stat: F) -> Option<Estimate>
where
    F: Fn(&[Vec<PhaseCounts>], &[Group]) -> Option<f64>,
{
    let conds: Vec<&SeedTable> = f.tables.iter().collect();
    bootstrap::two_level(&conds, |c| stat(c, &f.groups), bootstrap::REPLICATES, 0x5eed)
}

/// `stat` of each training seed of condition `c` alone (the other conditions pooled), in %:
/// `80.0 / 52.0 / 61.3`.
pub fn per_seed<F>(f: &Frame, c: usize, stat: F) -> String
where
    F: Fn(&[Vec<PhaseCounts>], &[Group]) -> Option<f64>,
{
    let pooled: Vec<Vec<PhaseCounts>> = f.tables.iter().map(|t| bootstrap::pooled(t)).collect();
    f.tables[c]
        .iter()
        .map(|seed| {
            let mut conds = pooled.clone();
            conds[c] = seed.clone();
            stat(&conds, &f.groups).map_or("-".into(), |x| format!("{:.1}", 100.0 * x))
        })
        .collect::<Vec<_>>()
        .join(" / ")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn c(a: usize, e: usize, s: usize) -> PhaseCounts {
        PhaseCounts { n_appr: a, n_exec: e, n_succ: s }
    }

    fn frame_of(tables: Vec<SeedTable>) -> Frame {
        let n = tables[0][0].len();
        Frame {
            labels: (1..=n).map(|i| format!("T{i}")).collect(),
            groups: (0..n).map(|i| if i == 0 { Group::Head } else { Group::Tail }).collect(),
            tables,
        }
    }

    #[test]
    fn statistics_follow_the_papers_definitions() {
        let g = [Group::Head, Group::Tail, Group::Tail];
        let full = [c(0, 10, 40), c(5, 5, 40), c(10, 0, 40)];
        let lt = [c(0, 10, 40), c(20, 10, 20), c(20, 10, 20)];
        assert_eq!(success(&lt, &g, Some(Group::Tail)), Some(0.4));
        assert!((degradation(&lt, &full, &g, Group::Tail).unwrap() - 0.5).abs() < 1e-12);
        assert_eq!(degradation(&lt, &full, &g, Group::Head), Some(0.0));
        // Per-task RR_appr: 4 and 2 → geometric mean √8.
        assert!((tail_rr(&lt, &full, &g, Phase::Approach).unwrap() - 8f64.sqrt()).abs() < 1e-12);
    }

    #[test]
    fn seeds_per_condition_are_kept_apart_and_premises_checked() {
        let full = vec![vec![c(0, 5, 45), c(0, 10, 40)]];
        let lt = vec![vec![c(0, 5, 45), c(0, 30, 20)], vec![c(0, 5, 45), c(0, 10, 40)]];
        let f = frame_of(vec![full, lt]);
        assert!(no_tail_failures(&f, Phase::Approach) && !no_tail_failures(&f, Phase::Execution));
        let tail = |x: &[Vec<PhaseCounts>], g: &[Group]| success(&x[1], g, Some(Group::Tail));
        assert_eq!(per_seed(&f, 1, tail), "40.0 / 80.0");
        let e = estimate(&f, tail).unwrap();
        assert!((e.value - 0.6).abs() < 1e-12 && e.lo < 0.45 && e.hi > 0.75, "{e:?}");
    }
}
