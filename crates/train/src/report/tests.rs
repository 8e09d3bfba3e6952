//! `vla report` on constructed `eval.json` files: the paper's Table 3 as integer counts (90
//! rollouts per task) must give back the paper's own RR_appr 400.89 % and RR_exec 164.34 %, the
//! verdicts must follow the intervals, and missing runs must stay missing.
use super::*;
use crate::eval::compare::compare;
use crate::eval::plan::{Plan, StepLimit};
use crate::eval::record::{test_manifest, EpisodeRecord, Manifest};
use crate::eval::summary::summarize;
use data::analysis::groups::Grouping;
use data::analysis::stats::{Outcome, Phase};
use std::collections::BTreeMap;

/// Paper Table 3 as (n_appr, n_exec, n_succ) of 90 rollouts (p × 90, rounded; the head rows
/// print no phases, so their failures are put in execution).
pub(crate) const FULL: [(usize, usize, usize); 10] = [
    (0, 19, 71),
    (0, 19, 71),
    (0, 33, 57),
    (7, 22, 61),
    (2, 26, 62),
    (4, 60, 26),
    (9, 34, 47),
    (15, 38, 37),
    (38, 25, 27),
    (8, 72, 10),
];
pub(crate) const LT: [(usize, usize, usize); 10] = [
    (0, 39, 51),
    (0, 36, 54),
    (0, 49, 41),
    (10, 29, 51),
    (29, 48, 13),
    (17, 50, 23),
    (84, 6, 0),
    (39, 49, 2),
    (64, 22, 4),
    (37, 53, 0),
];

/// A Core evaluation, 3 seeds x 30 episodes per task, with these counts per task.
pub(crate) fn eval(counts: &[(usize, usize, usize); 10]) -> EvalSummary {
    let tasks = data::task_set::parse_task_set("core").unwrap();
    let plan = Plan::new(tasks, vec![0, 1, 2], 30, StepLimit::Fixed(350)).unwrap();
    let mut recs = BTreeMap::new();
    for j in &plan.jobs {
        let (a, e, _) = counts[j.task];
        let k = j.seed as usize * 30 + j.episode;
        let o = if k < a {
            Outcome::ApproachFailed
        } else if k < a + e {
            Outcome::ExecutionFailed
        } else {
            Outcome::Success
        };
        let r = EpisodeRecord {
            task: plan.key(j).task,
            seed: j.seed,
            episode: j.episode,
            init: j.start.init(),
            layout_seed: None,
            success: o == Outcome::Success,
            steps: 100,
            max_steps: 350,
            approach_reached: o != Outcome::ApproachFailed,
            approach_step: (o != Outcome::ApproachFailed).then_some(30),
            approach_closest_m: None,
            object_moved_step: None,
            grasp_step: None,
            outcome: Some(o),
            error: None,
            worker: 0,
            wall_s: 1.0,
            policy_s: 0.1,
            env_s: 0.9,
            queries: None,
            video: None,
        };
        recs.insert(r.key(), r);
    }
    let m = Manifest { fast_render: true, ..test_manifest("vla") };
    summarize(&plan, &recs, &Grouping::libero_core_lt(), &m, &|_| None, None)
}

/// Writes `name/eval.json` under `dir` for each run and loads them as `vla report` does.
fn runs(dir: &Path, given: &[(&str, EvalSummary)]) -> Runs {
    let mut args = Vec::new();
    for (name, s) in given {
        let d = dir.join(name);
        std::fs::create_dir_all(&d).unwrap();
        std::fs::write(d.join("eval.json"), serde_json::to_string(s).unwrap()).unwrap();
        args.push(format!("{name}={}", d.display()));
    }
    Runs::load(&args).unwrap()
}

fn section<'a>(s: &'a [Section], name: &str) -> &'a Section {
    s.iter().find(|x| x.name == name).unwrap()
}

#[test]
fn table3_counts_give_back_the_papers_relative_risks_and_verdicts() {
    let d = tempfile::tempdir().unwrap();
    let r = runs(d.path(), &[("full", eval(&FULL)), ("lt", eval(&LT))]);
    let c = compare(&r.get("lt").unwrap().summary, &r.get("full").unwrap().summary, "lt", "full");
    let (ga, na) = table3::gm_ci(&c, Phase::Approach);
    let (ge, ne) = table3::gm_ci(&c, Phase::Execution);
    let (ga, ge) = (ga.unwrap(), ge.unwrap());
    assert_eq!((na, ne), (7, 7));
    // The paper's 400.89 % and 164.34 % to the last printed digit.
    assert!((100.0 * ga.0 - 400.89).abs() < 0.005, "{}", 100.0 * ga.0);
    assert!((100.0 * ge.0 - 164.34).abs() < 0.005, "{}", 100.0 * ge.0);
    // Var(ln GM) = Σ Katz variances / 49: 289.9–554.3 and 147.0–183.7.
    assert!((100.0 * ga.1 .0 - 289.91).abs() < 0.05 && (100.0 * ga.1 .1 - 554.35).abs() < 0.05, "{:?}", ga.1);
    assert!((100.0 * ge.1 .0 - 147.00).abs() < 0.05 && (100.0 * ge.1 .1 - 183.73).abs() < 0.05, "{:?}", ge.1);
    let s = build(&r, None);
    let t3 = &section(&s, "table3").body;
    assert!(t3.contains("**400.9 (289.9–554.3)** | **400.89**"), "{t3}");
    assert!(t3.contains("**164.3 (147.0–183.7)** | **164.34**"), "{t3}");
    // T5 under LT: p_appr 29/90, Eq. 4 48/61, n_exec/N 48/90 beside the paper's 0.533.
    assert!(t3.contains("| tail | T5 | 0.022 | 0.022 | 0.295 | 0.289 | 0.289 | 68.9 ± "), "{t3}");
    assert!(t3.contains(" | 68.9 ± 0.04 | 0.322 | 0.322 | 0.787 | 0.533 | 0.533 | 14.4 ± "), "{t3}");
    assert!(!t3.contains("Missing"), "{t3}");
    // Fig. 1 from the same counts: head 26.6 %, tail 65.6 %, as derived from the paper.
    let f1 = &section(&s, "fig1_degradation").body;
    assert!(f1.contains("| **head** |  | 26.6 (") && f1.contains(" | 26.6 |"), "{f1}");
    assert!(f1.contains("| **tail** |  | 65.6 (") && f1.contains(" | 65.6 |"), "{f1}");
    assert!(f1.contains("| T7 | tail | 100.0 ("), "{f1}");
    let v = verdict::findings(&r);
    let got: Vec<verdict::Verdict> = v.iter().map(|f| f.verdict).collect();
    use verdict::Verdict::*;
    assert_eq!(got, vec![Confirmed, Confirmed, Confirmed, NotRun, NotRun], "{v:?}");
    // Fig. 2: our counts are what eval.json records (the LT counts, from the grouping), the paper's beside.
    let f2 = &section(&s, "fig2_demos").body;
    assert!(f2.contains("| T2 | 28 | 47 | 28 | 28 |"), "{f2}");
    // Everything is written: markdown and PNGs.
    let out = d.path().join("results");
    let wrote = write(&out, &s).unwrap();
    for f in ["table3.md", "fig1_degradation.png", "fig2_demos.png", "fig4_apa.png", "verdicts.md", "README.md"] {
        assert!(wrote.contains(&out.join(f)), "{f} not in {wrote:?}");
    }
    // Its own index is rewritten; a README.md someone else wrote stops it before any file changes.
    write(&out, &s).unwrap();
    let mine = d.path().join("mine");
    std::fs::create_dir_all(&mine).unwrap();
    std::fs::write(mine.join("README.md"), "# Records\nby hand\n").unwrap();
    let err = write(&mine, &s).unwrap_err().to_string();
    assert!(err.contains("mine/README.md") && err.contains("not written by `vla report`"), "{err}");
    assert_eq!(std::fs::read_to_string(mine.join("README.md")).unwrap(), "# Records\nby hand\n");
    assert_eq!(std::fs::read_dir(&mine).unwrap().count(), 1, "nothing else written");
}

#[test]
fn missing_runs_are_reported_missing_and_apa_gains_get_newcombe_intervals() {
    let d = tempfile::tempdir().unwrap();
    // Only LT and APA. APA: 20 more successes on T1 and on T4 (from execution failures).
    let mut apa = LT;
    apa[0] = (0, 19, 71);
    apa[3] = (10, 9, 71);
    let r = runs(d.path(), &[("lt", eval(&LT)), ("apa", eval(&apa))]);
    let s = build(&r, None);
    let t3 = &section(&s, "table3").body;
    assert!(t3.contains("**Missing:** no evaluation was given for `full`"), "{t3}");
    assert!(t3.contains("FULL p_appr paper") && !t3.contains("Relative risk"), "{t3}");
    let f4 = &section(&s, "fig4_apa").body;
    // T1: 71/90 vs 51/90: +22.2 pp; Newcombe's interval excludes 0.
    assert!(f4.contains("| T1 | 56.7 (46.4–66.4) | 78.9 (69.4–86.0) | +22.2 (+8.6 to +34.8) |"), "{f4}");
    assert!(f4.contains("| **all** |") && f4.contains("| 26.5 | 36.1 |"), "{f4}");
    let v = verdict::findings(&r);
    use verdict::Verdict::*;
    assert_eq!(
        v.iter().map(|f| f.verdict).collect::<Vec<_>>(),
        vec![NotRun, NotRun, NotRun, Confirmed, Inconclusive],
        "{v:?}"
    );
    // Nothing of a missing run is invented: Fig. 1 without FULL shows the paper's values only.
    let f1 = &section(&s, "fig1_degradation").body;
    assert!(f1.contains("| T7 | tail | - | 100.0 |"), "{f1}");
    // The overview names what is not in the paper.
    let r = runs(d.path(), &[("mine", eval(&LT))]);
    let built = build(&r, None);
    let o = &section(&built, "summary").body;
    assert!(o.contains("| `mine` |") && o.contains("not in the paper"), "{o}");
    assert!(Runs::load(&["lt".to_string()]).unwrap_err().to_string().contains("NAME=DIR"));
    let e = Runs::load(&[format!("lt={}", d.path().join("nope").display())]).unwrap_err().to_string();
    assert!(e.contains("nope"), "{e}");
    let lt_dir = format!("lt={}", d.path().join("lt").display());
    assert!(
        matches!(Runs::load(&[lt_dir.clone(), lt_dir]), Err(ReportError::Duplicate(_))),
        "the same evaluation twice"
    );
}

#[test]
fn training_seeds_widen_the_verdicts_and_absent_failures_are_named() {
    let d = tempfile::tempdir().unwrap();
    // No approach failure anywhere (our clean layouts): findings 2 and 3 have nothing to measure.
    let no_appr = |c: &[(usize, usize, usize); 10]| c.map(|(a, e, s)| (0, a + e, s));
    let (full, lt) = (no_appr(&FULL), no_appr(&LT));
    let r = runs(d.path(), &[("full", eval(&full)), ("lt", eval(&lt))]);
    let v = verdict::findings(&r);
    use verdict::Verdict::*;
    assert_eq!(
        v.iter().map(|f| f.verdict).collect::<Vec<_>>()[..3],
        [Confirmed, PremiseAbsent, PremiseAbsent],
        "{v:?}"
    );
    // LT trained twice: the second seed as good as FULL on the tail. Pooled, the tail still
    // degrades, but the two-level interval now holds 0 (the seeds disagree).
    let mut lt_good = lt;
    lt_good[3..10].copy_from_slice(&full[3..10]);
    let one = runs(d.path(), &[("full", eval(&full)), ("lt", eval(&lt))]);
    let mut args = vec![format!("full={}", d.path().join("full").display())];
    let seed_dir = |n: &str, s: &EvalSummary| {
        let p = d.path().join(n);
        std::fs::create_dir_all(&p).unwrap();
        std::fs::write(p.join("eval.json"), serde_json::to_string(s).unwrap()).unwrap();
        format!("lt={}", p.display())
    };
    args.push(seed_dir("lt_s0", &eval(&lt)));
    args.push(seed_dir("lt_s1", &eval(&lt_good)));
    let two = Runs::load(&args).unwrap();
    assert_eq!(two.get("lt").unwrap().seeds.len(), 2);
    let (f1, f2) = (&verdict::findings(&one)[0], &verdict::findings(&two)[0]);
    assert_eq!((f1.verdict, f2.verdict), (Confirmed, Inconclusive), "{f1:?}\n{f2:?}");
    assert_eq!(f2.per_seed.matches(" / ").count(), 1, "{}", f2.per_seed);
    let body = verdict::section(&two).body;
    assert!(body.contains("`full` 1, `lt` 2") && body.contains("premise absent"), "{body}");
}
