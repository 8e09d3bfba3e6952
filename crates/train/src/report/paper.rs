//! The paper's published numbers, transcribed once from /work/shared/paper/long-tail-apa.tex
//! (Zhu et al., "Beyond the Majority: Long-tail Imitation Learning for Robotic Manipulation").
//! `vla report` prints them beside ours; nothing here is measured by this project.
//!
//! - Table 3 (`tab:fullvslt`, §III-D): per-task p_appr, p_exec and success (%) with the table's
//!   `±` values, FULL and LT. The head rows print `-` for p_appr and p_exec (`None` here). The
//!   printed p_exec column is n_exec / N (p_appr + p_exec = 1 − success in every tail row; see
//!   `data::analysis::stats` tests), not Eq. 4's conditional form.
//! - §III-D text: RR_appr = 400.89 %, RR_exec = 164.34 % (Eq. 6 over T4–T10).
//! - Table 1 (`tab:appendix_tasks`): the FULL / LT demo counts are `data::tasks::CORE_TASKS`,
//!   which the dataset construction already uses; Fig. 2 plots exactly these.
//! - Fig. 1 (`fig:LT problem`) and Fig. 4 (`fig:results_barchart`) are images whose values are
//!   not in the .tex. Fig. 1's relative degradation is derived here from Table 3's success
//!   rates; of Fig. 4 only the text's overall means survive (§V-A: 26.5 % → 36.1 %, "head and
//!   tail both better").
//! - Overall success of the other experiments: Table 2 (re-sampling), Table 4 (component
//!   ablation), Table 5 (augmented demos per tail task).

/// One row of Table 3 for one dataset: (p_appr, p_exec as printed = n_exec/N, success %, ±).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Table3Cell {
    pub p_appr: Option<f64>,
    pub p_exec_share: Option<f64>,
    pub success_pct: f64,
    /// The table's `\pmerror{..}` value, unit as printed (not stated in the paper).
    pub pm: f64,
}

const fn head(success_pct: f64, pm: f64) -> Table3Cell {
    Table3Cell { p_appr: None, p_exec_share: None, success_pct, pm }
}

const fn tail(p_appr: f64, p_exec_share: f64, success_pct: f64, pm: f64) -> Table3Cell {
    Table3Cell { p_appr: Some(p_appr), p_exec_share: Some(p_exec_share), success_pct, pm }
}

/// Table 3, LIBERO-Core-FULL, tasks 1-10 (index 0 = Task 1).
pub static TABLE3_FULL: [Table3Cell; 10] = [
    head(78.9, 0.15),
    head(78.9, 0.70),
    head(63.3, 0.33),
    tail(0.078, 0.244, 67.8, 0.04),
    tail(0.022, 0.289, 68.9, 0.04),
    tail(0.044, 0.667, 28.9, 0.70),
    tail(0.100, 0.378, 52.2, 0.04),
    tail(0.167, 0.422, 41.1, 0.44),
    tail(0.422, 0.278, 30.0, 0.04),
    tail(0.089, 0.800, 11.1, 0.00),
];

/// Table 3, LIBERO-Core-LT, tasks 1-10.
pub static TABLE3_LT: [Table3Cell; 10] = [
    head(56.7, 0.78),
    head(60.0, 0.00),
    head(45.6, 0.15),
    tail(0.111, 0.322, 56.7, 0.78),
    tail(0.322, 0.533, 14.4, 0.48),
    tail(0.189, 0.556, 25.6, 0.04),
    tail(0.933, 0.067, 0.0, 0.00),
    tail(0.433, 0.544, 2.2, 0.15),
    tail(0.711, 0.244, 4.4, 0.26),
    tail(0.411, 0.589, 0.0, 0.00),
];

/// §III-D: Eq. 6 over the tail tasks T4–T10, LT (exposed) vs FULL (reference), in %.
pub const RR_APPR_PCT: f64 = 400.89;
pub const RR_EXEC_PCT: f64 = 164.34;

/// §V-A (Fig. 4): mean success over the ten tasks, LT baseline and APA, in %.
pub const FIG4_LT_PCT: f64 = 26.5;
pub const FIG4_APA_PCT: f64 = 36.1;

/// The paper's overall success (%) of an experiment, by our config name (`configs/<name>.toml`,
/// `train.out = runs/<name>`), also for another run of the same condition: a training seed's
/// (`lt_s1`, headline.sh's `TRAIN_SEEDS`) or the reference FULL policy beside a FULL run
/// (`full_ref`). `full` and `lt` are the ten-task means of Table 3's rows (52.1, 26.6); Tables 2,
/// 4 and 5 and Fig. 4 print the LT baseline as 26.5.
pub fn overall_pct(name: &str) -> Option<(f64, &'static str)> {
    Some(match condition(name) {
        "full" => (table3_mean(&TABLE3_FULL, 0..10), "Table 3 (mean of T1-T10)"),
        "lt" => (table3_mean(&TABLE3_LT, 0..10), "Table 3 (mean of T1-T10); 26.5 in Tables 2, 4, 5 and Fig. 4"),
        "apa" => (FIG4_APA_PCT, "Fig. 4 / §V-A, Tables 4 and 5"),
        "resample_q075" => (25.1, "Table 2"),
        "resample_q050" => (25.1, "Table 2"),
        "resample_q025" => (27.1, "Table 2"),
        "apa_format_only" => (26.0, "Table 4"),
        "apa_aug_only" => (26.9, "Table 4"),
        "apa_n3" => (28.8, "Table 5"),
        "apa_n9" => (32.0, "Table 5"),
        _ => return None,
    })
}

/// The experiment a run name stands for: the name without a `_s<seed>` or `_ref` suffix.
fn condition(name: &str) -> &str {
    if let Some(base) = name.strip_suffix("_ref") {
        return base;
    }
    match name.rsplit_once("_s") {
        Some((base, seed)) if !seed.is_empty() && seed.bytes().all(|b| b.is_ascii_digit()) => base,
        _ => name,
    }
}

/// Mean success (%) of Table 3 rows `range` (0-based task indices).
pub fn table3_mean(rows: &[Table3Cell; 10], range: std::ops::Range<usize>) -> f64 {
    let n = range.len() as f64;
    rows[range].iter().map(|c| c.success_pct).sum::<f64>() / n
}

/// Head (T1-T3) and tail (T4-T10) index ranges, as the paper groups LIBERO-Core-LT.
pub const HEAD: std::ops::Range<usize> = 0..3;
pub const TAIL: std::ops::Range<usize> = 3..10;

/// Fig. 1 as derived from Table 3: relative degradation (FULL − LT) / FULL of the success
/// rate, per task (index 0 = T1), in %.
pub fn degradation_pct(task: usize) -> Option<f64> {
    let (f, l) = (TABLE3_FULL.get(task)?.success_pct, TABLE3_LT.get(task)?.success_pct);
    (f > 0.0).then(|| 100.0 * (f - l) / f)
}

/// Fig. 1 for a group: the degradation of the group's mean success rate, in %.
pub fn group_degradation_pct(range: std::ops::Range<usize>) -> f64 {
    let (f, l) = (table3_mean(&TABLE3_FULL, range.clone()), table3_mean(&TABLE3_LT, range));
    100.0 * (f - l) / f
}

#[cfg(test)]
mod tests {
    use super::*;
    use data::analysis::stats::geometric_mean;

    #[test]
    fn transcription_reproduces_the_papers_own_summaries() {
        // §III-D: FULL 52.1 % (head 73.7, tail 42.9), LT 26.6 % (54.1, 14.8).
        let r1 = |x: f64| (x * 10.0).round() / 10.0;
        assert_eq!(r1(table3_mean(&TABLE3_FULL, 0..10)), 52.1);
        assert_eq!(r1(table3_mean(&TABLE3_FULL, HEAD)), 73.7);
        assert_eq!(r1(table3_mean(&TABLE3_FULL, TAIL)), 42.9);
        assert_eq!(r1(table3_mean(&TABLE3_LT, 0..10)), 26.6);
        assert_eq!(r1(table3_mean(&TABLE3_LT, HEAD)), 54.1);
        assert_eq!(r1(table3_mean(&TABLE3_LT, TAIL)), 14.8);
        // Every tail row: p_appr + p_exec (printed) + success = 1 up to rounding.
        for t in [&TABLE3_FULL, &TABLE3_LT] {
            for c in &t[TAIL] {
                let s = c.p_appr.unwrap() + c.p_exec_share.unwrap() + c.success_pct / 100.0;
                assert!((s - 1.0).abs() < 2e-3, "{c:?}");
            }
        }
        // Eq. 6 from the transcribed rows gives the text's RRs up to rounding.
        let rr = |f: &dyn Fn(&Table3Cell) -> f64| {
            let v: Vec<f64> = TAIL.map(|i| f(&TABLE3_LT[i]) / f(&TABLE3_FULL[i])).collect();
            100.0 * geometric_mean(&v).unwrap()
        };
        assert!((rr(&|c| c.p_appr.unwrap()) - RR_APPR_PCT).abs() < 1.0);
        assert!((rr(&|c| c.p_exec_share.unwrap() / (1.0 - c.p_appr.unwrap())) - RR_EXEC_PCT).abs() < 0.2);
        assert_eq!(overall_pct("apa").map(|p| p.0), Some(36.1));
        assert_eq!(overall_pct("nonexistent"), None);
        // Other runs of a condition: training seeds and the reference FULL policy.
        assert_eq!(overall_pct("lt_s2"), overall_pct("lt"));
        assert_eq!(overall_pct("apa_n9_s1").map(|p| p.0), Some(32.0));
        assert_eq!(overall_pct("full_ref"), overall_pct("full"));
        assert_eq!(overall_pct("apa_aug_only").map(|p| p.0), Some(26.9));
        assert_eq!(overall_pct("lt_sx"), None);
        // Fig. 1 derived: the tail degrades far more than the head.
        assert!((group_degradation_pct(HEAD) - 26.6).abs() < 0.1);
        assert!((group_degradation_pct(TAIL) - 65.6).abs() < 0.1);
        assert_eq!(degradation_pct(6), Some(100.0));
    }
}
