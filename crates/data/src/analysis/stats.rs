//! Closed-loop statistics of the paper's phase-wise failure analysis (§III-D): per-task counts
//! n_appr / n_exec / n_succ, p_appr (Eq. 3), p_exec (Eq. 4), success rates with a Wilson 95%
//! interval, relative risk per task (Eq. 5) and its geometric mean over the tail tasks (Eq. 6);
//! for `vla report`'s verdicts also 95% intervals of a risk ratio (Katz), of Eq. 6 and of a
//! difference of two success rates (Newcombe). All pure functions.
use serde::{Deserialize, Serialize};

/// How one rollout ended, in the paper's two phases.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Outcome {
    /// Never reached the primary object's vicinity.
    ApproachFailed,
    /// Reached it, then failed to complete the task.
    ExecutionFailed,
    Success,
}

/// Phase counts of one task.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct PhaseCounts {
    pub n_appr: usize,
    pub n_exec: usize,
    pub n_succ: usize,
}

impl PhaseCounts {
    pub fn add(&mut self, o: Outcome) {
        match o {
            Outcome::ApproachFailed => self.n_appr += 1,
            Outcome::ExecutionFailed => self.n_exec += 1,
            Outcome::Success => self.n_succ += 1,
        }
    }
    pub fn total(&self) -> usize {
        self.n_appr + self.n_exec + self.n_succ
    }
    /// Eq. 3: unconditional probability of failing in the approach phase.
    pub fn p_appr(&self) -> Option<f64> {
        ratio(self.n_appr, self.total())
    }
    /// Eq. 4: probability of failing in execution given a successful approach.
    pub fn p_exec(&self) -> Option<f64> {
        ratio(self.n_exec, self.n_exec + self.n_succ)
    }
    /// n_exec / N: the unconditional share of rollouts that fail in execution. This is what the
    /// paper's Table 3 prints in its p_exec column (there p_appr + p_exec = 1 - success in every
    /// row); Eq. 4 and the relative risk use the conditional `p_exec`.
    pub fn p_exec_share(&self) -> Option<f64> {
        ratio(self.n_exec, self.total())
    }
    pub fn success_rate(&self) -> Option<f64> {
        ratio(self.n_succ, self.total())
    }
}

fn ratio(a: usize, b: usize) -> Option<f64> {
    (b > 0).then(|| a as f64 / b as f64)
}

/// The standard normal 97.5% quantile.
const Z95: f64 = 1.959_963_984_540_054;

/// Wilson score interval for a binomial proportion at 95% (z = 1.96).
pub fn wilson_95(successes: usize, n: usize) -> (f64, f64) {
    if n == 0 {
        return (0.0, 1.0);
    }
    let z = Z95;
    let (n, p) = (n as f64, successes as f64 / n as f64);
    let denom = 1.0 + z * z / n;
    let centre = (p + z * z / (2.0 * n)) / denom;
    let half = z * ((p * (1.0 - p) / n + z * z / (4.0 * n * n)).sqrt()) / denom;
    // At p = 0 (p = 1) the bound is exactly 0 (1); rounding would otherwise leave 1e-16 off.
    let lo = if successes == 0 { 0.0 } else { (centre - half).max(0.0) };
    let hi = if successes as f64 == n { 1.0 } else { (centre + half).min(1.0) };
    (lo, hi)
}

/// Mean and sample standard deviation.
pub fn mean_std(xs: &[f64]) -> (f64, f64) {
    if xs.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let m = xs.iter().sum::<f64>() / xs.len() as f64;
    if xs.len() < 2 {
        return (m, 0.0);
    }
    let v = xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (xs.len() - 1) as f64;
    (m, v.sqrt())
}

/// Which phase a relative risk is about.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    Approach,
    Execution,
}

/// A per-task relative risk and whether a zero correction was needed.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RelativeRisk {
    pub rr: f64,
    /// True when a zero count forced the Haldane–Anscombe correction (+0.5 to the failure and
    /// non-failure counts of this phase in both groups).
    pub corrected: bool,
}

/// (failures, trials) of a phase: (n_appr, N) for the approach, (n_exec, n_exec + n_succ) for
/// the execution.
pub fn phase_counts(c: &PhaseCounts, phase: Phase) -> (usize, usize) {
    match phase {
        Phase::Approach => (c.n_appr, c.total()),
        Phase::Execution => (c.n_exec, c.n_exec + c.n_succ),
    }
}

/// Eq. 5: RR = p_phase(exposed) / p_phase(reference). A zero failure count in either group would
/// make the ratio 0 or infinite; then both groups get +0.5 failures and +0.5 non-failures
/// (Haldane–Anscombe), which keeps the ratio finite and equal to 1 when both groups are zero
/// (`corrected` is set). `None` when a group has no trials of the phase at all (e.g. no
/// execution phase because every rollout failed the approach): its p is undefined, and a
/// correction would invent one from nothing.
pub fn relative_risk(exposed: &PhaseCounts, reference: &PhaseCounts, phase: Phase) -> Option<RelativeRisk> {
    let (fe, ne) = phase_counts(exposed, phase);
    let (fr, nr) = phase_counts(reference, phase);
    risk_ratio(fe, ne, fr, nr).map(|r| r.0)
}

/// `relative_risk` on raw (failures, trials) of both groups, with the variance of ln RR by
/// Katz's method, 1/a − 1/n₁ + 1/c − 1/n₂, on the same (corrected) counts.
pub fn risk_ratio(fe: usize, ne: usize, fr: usize, nr: usize) -> Option<(RelativeRisk, f64)> {
    if ne == 0 || nr == 0 {
        return None;
    }
    let zero = fe == 0 || fr == 0;
    let (fe, ne, fr, nr) = if zero {
        (fe as f64 + 0.5, ne as f64 + 1.0, fr as f64 + 0.5, nr as f64 + 1.0)
    } else {
        (fe as f64, ne as f64, fr as f64, nr as f64)
    };
    let var_ln = 1.0 / fe - 1.0 / ne + 1.0 / fr - 1.0 / nr;
    Some((RelativeRisk { rr: (fe / ne) / (fr / nr), corrected: zero }, var_ln.max(0.0)))
}

/// The 95% interval of a ratio whose logarithm has variance `var_ln` (normal on the log scale).
pub fn log_normal_95(ratio: f64, var_ln: f64) -> (f64, f64) {
    let h = Z95 * var_ln.sqrt();
    (ratio * (-h).exp(), ratio * h.exp())
}

/// Eq. 6 with a 95% interval: the geometric mean of per-task risk ratios, each given with the
/// variance of its logarithm (`risk_ratio`). ln GM is the mean of the ln RRs; taking the tasks
/// as independent, Var(ln GM) = Σ Var(ln RRᵢ) / k².
pub fn geometric_mean_95(rrs: &[(f64, f64)]) -> Option<(f64, (f64, f64))> {
    let gm = geometric_mean(&rrs.iter().map(|r| r.0).collect::<Vec<_>>())?;
    let k = rrs.len() as f64;
    let var = rrs.iter().map(|r| r.1).sum::<f64>() / (k * k);
    Some((gm, log_normal_95(gm, var)))
}

/// The 95% interval of p₁ − p₂ for two independent binomial proportions (Newcombe's hybrid
/// score method, built from the two Wilson intervals). `None` when a group has no trials.
pub fn difference_95(s1: usize, n1: usize, s2: usize, n2: usize) -> Option<(f64, (f64, f64))> {
    if n1 == 0 || n2 == 0 {
        return None;
    }
    let (p1, p2) = (s1 as f64 / n1 as f64, s2 as f64 / n2 as f64);
    let ((l1, u1), (l2, u2)) = (wilson_95(s1, n1), wilson_95(s2, n2));
    let d = p1 - p2;
    let lo = d - ((p1 - l1).powi(2) + (u2 - p2).powi(2)).sqrt();
    let hi = d + ((u1 - p1).powi(2) + (p2 - l2).powi(2)).sqrt();
    Some((d, (lo, hi)))
}

/// Eq. 6: geometric mean of per-task relative risks.
pub fn geometric_mean(xs: &[f64]) -> Option<f64> {
    if xs.is_empty() || xs.iter().any(|x| !(x.is_finite() && *x > 0.0)) {
        return None;
    }
    Some((xs.iter().map(|x| x.ln()).sum::<f64>() / xs.len() as f64).exp())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn counts(a: usize, e: usize, s: usize) -> PhaseCounts {
        PhaseCounts { n_appr: a, n_exec: e, n_succ: s }
    }

    #[test]
    fn phase_probabilities_match_the_paper_definitions() {
        // 90 rollouts, 10 approach failures, 20 execution failures.
        let c = counts(10, 20, 60);
        assert!((c.p_appr().unwrap() - 10.0 / 90.0).abs() < 1e-12);
        assert!((c.p_exec().unwrap() - 20.0 / 80.0).abs() < 1e-12);
        assert!((c.success_rate().unwrap() - 60.0 / 90.0).abs() < 1e-12);
        assert_eq!(counts(0, 0, 0).p_appr(), None);
        assert_eq!(counts(5, 0, 0).p_exec(), None);
    }

    #[test]
    fn wilson_interval_known_values() {
        let (lo, hi) = wilson_95(5, 10);
        assert!((lo - 0.2366).abs() < 1e-3 && (hi - 0.7634).abs() < 1e-3, "{lo} {hi}");
        let (lo, hi) = wilson_95(0, 30);
        assert_eq!(lo, 0.0);
        assert!((hi - 0.1135).abs() < 1e-3, "{hi}");
        let (lo, hi) = wilson_95(30, 30);
        assert!((lo - 0.8865).abs() < 1e-3 && hi == 1.0);
    }

    #[test]
    fn relative_risk_and_geometric_mean() {
        // Table 3, task 4: p_appr 0.111 (LT) vs 0.078 (FULL) at 90 rollouts each: 10/90 vs 7/90.
        let rr = relative_risk(&counts(10, 20, 60), &counts(7, 20, 63), Phase::Approach).unwrap();
        assert!(!rr.corrected);
        assert!((rr.rr - 10.0 / 7.0).abs() < 1e-12);
        // Zero in the reference: corrected and finite.
        let rr = relative_risk(&counts(30, 0, 0), &counts(0, 5, 25), Phase::Approach).unwrap();
        assert!(rr.corrected && rr.rr.is_finite() && rr.rr > 1.0);
        // Both zero: exactly 1 after correction when trials are equal.
        let rr = relative_risk(&counts(0, 3, 27), &counts(0, 4, 26), Phase::Approach).unwrap();
        assert!(rr.corrected && (rr.rr - 1.0).abs() < 1e-12);
        // No execution trials in the exposed group: undefined, not invented.
        assert_eq!(relative_risk(&counts(30, 0, 0), &counts(3, 9, 18), Phase::Execution), None);
        let g = geometric_mean(&[4.0, 1.0, 0.25, 16.0]).unwrap();
        assert!((g - 2.0).abs() < 1e-12);
        assert_eq!(geometric_mean(&[]), None);
    }

    #[test]
    fn table3_geometric_mean_of_the_approach_relative_risk() {
        // Paper Table 3, tail tasks 4-10: p_appr under LT and FULL. Eq. 6 gives the reported
        // RR_appr ≈ 400.89% (401.6% from the rounded table values).
        let lt = [0.111, 0.322, 0.189, 0.933, 0.433, 0.711, 0.411];
        let full = [0.078, 0.022, 0.044, 0.100, 0.167, 0.422, 0.089];
        let rr: Vec<f64> = lt.iter().zip(full).map(|(l, f)| l / f).collect();
        assert!((geometric_mean(&rr).unwrap() - 4.0157).abs() < 1e-3);
    }

    #[test]
    fn table3_execution_column_is_the_unconditional_share_and_gives_the_reported_rr() {
        // In every row of Table 3, p_appr + p_exec = 1 - success: the printed p_exec column is
        // n_exec / N (`p_exec_share`), not Eq. 4's n_exec / (n_exec + n_succ). Converted to Eq. 4
        // (divide by 1 - p_appr), the geometric mean of the LT/FULL ratios over T4-T10 is
        // 164.25%, the paper's 164.34% up to the table's rounding: the paper is consistent.
        // (Taking the printed column as if it were Eq. 4 would give 84.2% instead.)
        let (lt_a, lt_e, lt_s): ([f64; 7], [f64; 7], [f64; 7]) = (
            [0.111, 0.322, 0.189, 0.933, 0.433, 0.711, 0.411],
            [0.322, 0.533, 0.556, 0.067, 0.544, 0.244, 0.589],
            [0.567, 0.144, 0.256, 0.0, 0.022, 0.044, 0.0],
        );
        let (full_a, full_e, full_s): ([f64; 7], [f64; 7], [f64; 7]) = (
            [0.078, 0.022, 0.044, 0.100, 0.167, 0.422, 0.089],
            [0.244, 0.289, 0.667, 0.378, 0.422, 0.278, 0.800],
            [0.678, 0.689, 0.289, 0.522, 0.411, 0.300, 0.111],
        );
        for i in 0..7 {
            assert!((lt_a[i] + lt_e[i] + lt_s[i] - 1.0).abs() < 2e-3, "LT row {}", i + 4);
            assert!((full_a[i] + full_e[i] + full_s[i] - 1.0).abs() < 2e-3, "FULL row {}", i + 4);
        }
        let eq4 = |a: f64, e: f64| e / (1.0 - a);
        let rr: Vec<f64> = (0..7).map(|i| eq4(lt_a[i], lt_e[i]) / eq4(full_a[i], full_e[i])).collect();
        assert!((geometric_mean(&rr).unwrap() - 1.6425).abs() < 1e-3, "{:?}", geometric_mean(&rr));
        let as_printed: Vec<f64> = (0..7).map(|i| lt_e[i] / full_e[i]).collect();
        assert!((geometric_mean(&as_printed).unwrap() - 0.8418).abs() < 1e-3);
        // Our counts reproduce the conversion: T5 under LT, 90 rollouts: 29 / 48 / 13.
        let c = counts(29, 48, 13);
        assert!((c.p_exec_share().unwrap() - 48.0 / 90.0).abs() < 1e-12);
        assert!((c.p_exec().unwrap() - eq4(29.0 / 90.0, 48.0 / 90.0)).abs() < 1e-12);
    }

    #[test]
    fn katz_interval_geometric_mean_interval_and_newcombe_difference() {
        // 20/100 vs 10/100: RR 2, Var ln RR = 1/20 - 1/100 + 1/10 - 1/100 = 0.13.
        let (rr, v) = risk_ratio(20, 100, 10, 100).unwrap();
        assert!(!rr.corrected && (rr.rr - 2.0).abs() < 1e-12 && (v - 0.13).abs() < 1e-12);
        let (lo, hi) = log_normal_95(rr.rr, v);
        assert!((lo - 0.9866).abs() < 1e-3 && (hi - 4.0545).abs() < 1e-3, "{lo} {hi}");
        // The same counts as relative_risk, corrected on a zero.
        let (rz, _) = risk_ratio(0, 30, 3, 30).unwrap();
        assert_eq!(Some(rz), relative_risk(&counts(0, 5, 25), &counts(3, 5, 22), Phase::Approach));
        assert_eq!(risk_ratio(1, 0, 1, 5), None);
        // Two identical tasks: the GM is the RR, its log-variance halves.
        let (gm, (glo, ghi)) = geometric_mean_95(&[(2.0, 0.13), (2.0, 0.13)]).unwrap();
        assert!((gm - 2.0).abs() < 1e-12);
        assert!((glo - 2.0 * (-1.959_964 * 0.065f64.sqrt()).exp()).abs() < 1e-5 && ghi > 2.0);
        // Newcombe (1998) Table II example (a): 56/70 - 48/80 = 0.2000, 95% CI 0.0524 to 0.3339.
        let (d, (lo, hi)) = difference_95(56, 70, 48, 80).unwrap();
        assert!((d - 0.2).abs() < 1e-12 && (lo - 0.0524).abs() < 5e-4 && (hi - 0.3339).abs() < 5e-4, "{lo} {hi}");
        assert_eq!(difference_95(1, 0, 1, 1), None);
    }

    #[test]
    fn mean_std_sample() {
        let (m, s) = mean_std(&[1.0, 2.0, 3.0]);
        assert!((m - 2.0).abs() < 1e-12 && (s - 1.0).abs() < 1e-12);
    }
}
