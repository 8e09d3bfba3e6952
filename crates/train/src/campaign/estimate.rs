//! The compute a campaign has left: per step not yet complete, its expected wall time on one
//! machine — the step's own earlier finished attempts when the timings log has them (a step
//! whose outputs were removed), else the campaign file's `minutes` — less what its interrupted
//! attempts since then already did (a resumed program continues its output), never below a
//! tenth of it. Summed as wall time run one after another and as CPU time (wall x CPUs), the
//! figure a cluster divides by its cores.
use super::complete::Status;
use super::expand::Plan;
use crate::report::timings::StepRecord;

#[derive(Debug, Clone, PartialEq)]
pub struct StepEstimate {
    pub name: String,
    /// Minutes left; `None` when nothing tells (no `minutes`, no earlier attempt).
    pub minutes: Option<f64>,
}

#[derive(Debug, Clone, PartialEq, Default)]
pub struct Estimate {
    pub steps: Vec<StepEstimate>,
    pub wall_min: f64,
    pub cpu_min: f64,
    /// Steps left with no estimate.
    pub unknown: usize,
}

/// `status[i]` is step i's; `log` the campaign's timings records, oldest first.
pub fn estimate(plan: &Plan, status: &[Status], log: &[StepRecord]) -> Estimate {
    let mut e = Estimate::default();
    for (step, st) in plan.steps.iter().zip(status) {
        if st.is_complete() {
            continue;
        }
        let mine: Vec<&StepRecord> = log.iter().filter(|r| r.step == step.name).collect();
        let last_done = mine.iter().rposition(|r| r.status == "done");
        let measured = last_done.map(|i| {
            let first = mine[..i].iter().rposition(|r| r.status == "done").map_or(0, |j| j + 1);
            mine[first..=i].iter().map(|r| r.wall_s).sum::<f64>() / 60.0
        });
        let full = measured.or(step.minutes);
        let spent: f64 = mine[last_done.map_or(0, |i| i + 1)..].iter().map(|r| r.wall_s).sum::<f64>() / 60.0;
        let left = full.map(|m| if matches!(st, Status::Always) { m } else { (m - spent).max(m / 10.0) });
        match left {
            Some(m) => {
                e.wall_min += m;
                e.cpu_min += m * step.cpus as f64;
            }
            None => e.unknown += 1,
        }
        e.steps.push(StepEstimate { name: step.name.clone(), minutes: left });
    }
    e
}

/// `h:mm` of minutes.
pub fn hm(minutes: f64) -> String {
    let m = minutes.max(0.0).round() as u64;
    format!("{}:{:02}", m / 60, m % 60)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::campaign::expand::{Check, Step, StepKind};

    fn step(name: &str, minutes: Option<f64>, cpus: u32) -> Step {
        Step {
            name: name.into(),
            kind: StepKind::Train,
            args: vec![],
            resume_if: None,
            needs: vec![],
            cpus,
            minutes,
            check: Check::Always,
        }
    }

    fn rec(step: &str, status: &str, wall_s: f64) -> StepRecord {
        StepRecord { step: step.into(), status: status.into(), wall_s, started: None, finished: None, machine: None }
    }

    #[test]
    fn done_steps_cost_nothing_and_the_log_beats_the_file() {
        let plan = Plan {
            about: String::new(),
            state: "s".into(),
            steps: vec![step("a", Some(60.0), 2), step("b", Some(30.0), 1), step("c", None, 1), step("d", None, 1)],
            restores: vec![],
            grows: vec![],
        };
        let st = [Status::Complete, Status::Missing, Status::Missing, Status::Partial("x".into())];
        // b ran once for 20 min (since removed); d was stopped after 5 min with nothing to go by.
        let log = [rec("b", "interrupted", 600.0), rec("b", "done", 600.0), rec("d", "interrupted", 300.0)];
        let e = estimate(&plan, &st, &log);
        assert_eq!(e.steps.len(), 3);
        assert_eq!(e.steps[0], StepEstimate { name: "b".into(), minutes: Some(20.0) });
        assert_eq!(e.unknown, 2);
        assert!((e.wall_min - 20.0).abs() < 1e-9 && (e.cpu_min - 20.0).abs() < 1e-9);
    }

    #[test]
    fn a_partial_step_is_charged_what_is_left() {
        let plan = Plan {
            about: String::new(),
            state: "s".into(),
            steps: vec![step("t", Some(100.0), 2)],
            restores: vec![],
            grows: vec![],
        };
        let log = [rec("t", "interrupted", 40.0 * 60.0)];
        let e = estimate(&plan, &[Status::Partial("step 4 of 10".into())], &log);
        assert!((e.wall_min - 60.0).abs() < 1e-9, "{e:?}");
        assert!((e.cpu_min - 120.0).abs() < 1e-9);
        let log = [rec("t", "interrupted", 200.0 * 60.0)];
        let e = estimate(&plan, &[Status::Partial("x".into())], &log);
        assert!((e.wall_min - 10.0).abs() < 1e-9, "never below a tenth: {e:?}");
        assert_eq!(hm(125.4), "2:05");
    }
}
