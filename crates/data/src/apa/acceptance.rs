//! Whether a grafted rollout becomes an augmented demo (paper §IV Step 2). A head segment replayed
//! open loop around a different object can end beside it (kept) or run into it: the bowl's
//! approach path hits taller tail objects (measured: cream cheese replays clean, alphabet soup,
//! ketchup and the wine bottle are touched part-way). Contact counts miss such hits; two
//! signals do not, and a rollout is *disturbed* at the first observation where either fires:
//! - the grafted object stands more than a threshold (1 mm) from where it started
//!   ([`first_disturbance`]);
//! - the end effector has left the source demo's path by more than a threshold
//!   ([`first_deviation`]): without contact the open-loop replay reproduces the source path to
//!   ~1e-15 m, so a deviation means the robot pressed on something (a heavy can deflects the
//!   fingers several steps before it moves itself).
//!
//! Rules for disturbed rollouts:
//! - [`DisturbanceRule::Drop`]: drop them.
//! - [`DisturbanceRule::Cut`]: keep the steps before the disturbance, if that shorter segment
//!   still ends near the object; drop otherwise.
//!
//! Every kept segment must end with the end effector near the object (the approach rule of the
//! evaluation, `crate::analysis::phases::ApproachRule`, passed in as `near`).
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DisturbanceRule {
    Drop,
    Cut,
}

/// Why a rollout was dropped.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "reason")]
pub enum DropReason {
    /// The object moved (first seen at observation `at`) and the rule drops disturbed rollouts.
    Disturbed { at: usize },
    /// The segment (after any cut) does not end near the object.
    NotNear { len: usize },
    /// Cutting before the disturbance leaves no steps.
    CutToNothing { at: usize },
    /// The head demo's executed actions could not be recovered (a DART demo whose seeded rollout
    /// re-derives another action at `step`), so its path cannot be replayed and it is not tried.
    NotReplayable { step: usize },
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "verdict")]
pub enum Verdict {
    /// Keep steps `[0, len)`; `cut` when that is shorter than the replayed segment.
    Keep {
        len: usize,
        cut: bool,
    },
    Drop(DropReason),
}

impl Verdict {
    pub fn kept_len(&self) -> Option<usize> {
        match self {
            Verdict::Keep { len, .. } => Some(*len),
            Verdict::Drop(_) => None,
        }
    }
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// First observation index at which `object[t]` is more than `threshold` from `object[0]`.
pub fn first_disturbance(object: &[[f64; 3]], threshold: f64) -> Option<usize> {
    let o = *object.first()?;
    object.iter().position(|&p| dist(p, o) > threshold)
}

/// First index at which paths `a` and `b` are more than `threshold` apart (over their common length).
pub fn first_deviation(a: &[[f64; 3]], b: &[[f64; 3]], threshold: f64) -> Option<usize> {
    a.iter().zip(b).position(|(&p, &q)| dist(p, q) > threshold)
}

/// The earlier of two optional indices.
pub fn earliest(a: Option<usize>, b: Option<usize>) -> Option<usize> {
    match (a, b) {
        (Some(x), Some(y)) => Some(x.min(y)),
        (x, None) => x,
        (None, y) => y,
    }
}

/// Judges one replay of `ee.len() - 1` steps: `ee[t]` and `object[t]` are the end-effector and
/// object positions at observation t (t = 0 before the first action, t = len after the last);
/// `disturbed_at` is the first disturbed observation (see the module docs), if any.
pub fn judge(
    ee: &[[f64; 3]],
    object: &[[f64; 3]],
    disturbed_at: Option<usize>,
    rule: DisturbanceRule,
    near: impl Fn([f64; 3], [f64; 3]) -> bool,
) -> Verdict {
    if ee.is_empty() || object.is_empty() {
        return Verdict::Drop(DropReason::NotNear { len: 0 });
    }
    let steps = ee.len().min(object.len()) - 1;
    let ends_near = |len: usize| near(ee[len], object[len]);
    match disturbed_at.filter(|&d| d <= steps) {
        None if ends_near(steps) => Verdict::Keep { len: steps, cut: false },
        None => Verdict::Drop(DropReason::NotNear { len: steps }),
        Some(at) => match rule {
            DisturbanceRule::Drop => Verdict::Drop(DropReason::Disturbed { at }),
            // Steps [0, at-1) end at observation at-1, the last undisturbed one.
            DisturbanceRule::Cut if at < 2 => Verdict::Drop(DropReason::CutToNothing { at }),
            DisturbanceRule::Cut if ends_near(at - 1) => Verdict::Keep { len: at - 1, cut: true },
            DisturbanceRule::Cut => Verdict::Drop(DropReason::NotNear { len: at - 1 }),
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// 10 steps: the gripper moves from 30 cm away to the object in x.
    fn path() -> Vec<[f64; 3]> {
        (0..=10).map(|t| [0.3 - 0.03 * t as f64, 0.0, 0.95]).collect()
    }
    fn near(ee: [f64; 3], obj: [f64; 3]) -> bool {
        (ee[0] - obj[0]).hypot(ee[1] - obj[1]) <= 0.07
    }

    #[test]
    fn clean_rollouts_are_kept_whole() {
        let obj = vec![[0.0, 0.0, 0.9]; 11];
        for rule in [DisturbanceRule::Drop, DisturbanceRule::Cut] {
            assert_eq!(
                judge(&path(), &obj, first_disturbance(&obj, 1e-3), rule, near),
                Verdict::Keep { len: 10, cut: false }
            );
        }
        let far = vec![[0.5, 0.5, 0.9]; 11];
        assert_eq!(
            judge(&path(), &far, None, DisturbanceRule::Cut, near),
            Verdict::Drop(DropReason::NotNear { len: 10 })
        );
    }

    #[test]
    fn a_touch_is_cut_or_dropped_by_rule() {
        // Touched at observation 9 (2 mm), knocked away afterwards.
        let mut obj = vec![[0.0, 0.0, 0.9]; 11];
        obj[9] = [0.002, 0.0, 0.9];
        obj[10] = [0.05, 0.0, 0.85];
        let at = first_disturbance(&obj, 1e-3);
        assert_eq!(at, Some(9));
        assert_eq!(
            judge(&path(), &obj, at, DisturbanceRule::Drop, near),
            Verdict::Drop(DropReason::Disturbed { at: 9 })
        );
        // Observation 8 is at x = 0.06, within 7 cm: keep 8 steps.
        assert_eq!(judge(&path(), &obj, at, DisturbanceRule::Cut, near), Verdict::Keep { len: 8, cut: true });
        // Sub-millimetre settling is not a disturbance.
        let mut calm = vec![[0.0, 0.0, 0.9]; 11];
        calm[3] = [0.0, 0.0, 0.8995];
        assert_eq!(first_disturbance(&calm, 1e-3), None);
        // Touched early, far from the object: the cut segment does not end near it.
        let mut early = vec![[0.0, 0.0, 0.9]; 11];
        early[4..].iter_mut().for_each(|p| p[0] = 0.01);
        let at = first_disturbance(&early, 1e-3);
        assert_eq!(
            judge(&path(), &early, at, DisturbanceRule::Cut, near),
            Verdict::Drop(DropReason::NotNear { len: 3 })
        );
        let still = vec![[0.0, 0.0, 0.9]; 11];
        assert_eq!(
            judge(&path(), &still, Some(1), DisturbanceRule::Cut, near),
            Verdict::Drop(DropReason::CutToNothing { at: 1 })
        );
        assert_eq!(Verdict::Keep { len: 3, cut: true }.kept_len(), Some(3));
        assert_eq!(judge(&[], &[], None, DisturbanceRule::Cut, near), Verdict::Drop(DropReason::NotNear { len: 0 }));
    }

    #[test]
    fn a_deflected_robot_path_is_a_disturbance_too() {
        let src = path();
        let mut ee = path();
        ee[7][2] += 0.0005; // half a millimetre: within tolerance
        ee[8][2] += 0.003;
        let obj = vec![[0.0, 0.0, 0.9]; 11];
        let dev = first_deviation(&ee, &src, 1e-3);
        assert_eq!(dev, Some(8));
        let at = earliest(first_disturbance(&obj, 1e-3), dev);
        assert_eq!(at, Some(8));
        assert_eq!(earliest(Some(3), Some(8)), Some(3));
        assert_eq!(earliest(None, None), None);
        // Observation 7 is at x = 0.09: a cut there is not near the object.
        assert_eq!(judge(&ee, &obj, at, DisturbanceRule::Cut, near), Verdict::Drop(DropReason::NotNear { len: 7 }));
        // A disturbance index past the replay is ignored.
        assert_eq!(judge(&src, &obj, Some(11), DisturbanceRule::Drop, near), Verdict::Keep { len: 10, cut: false });
    }
}
