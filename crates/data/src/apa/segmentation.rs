//! APA Step 1, head-task trajectory segmentation (paper §IV): "we identify the segment where the
//! robot arm is approaching the target by monitoring its proprioceptive perception (e.g., the
//! gripper's degree of openness or closure)". The approach ends at the first step at which the
//! gripper starts closing; the kept segment is steps `[0, end)`, so the state after the segment's
//! last action is the pre-grasp pose next to the object.
//!
//! Two readings of "starts closing", selectable:
//! - [`CutRule::GripperAction`]: the first action whose gripper command is > 0 (close) after one
//!   that was <= 0 (open). Exact for scripted and teleoperated LIBERO demos (commands are ±1).
//! - [`CutRule::GripperQpos`]: the first step from which the finger opening (qpos[0] − qpos[1])
//!   shrinks at each of the next [`CLOSING_STEPS`] steps and by more than `min_drop` metres in
//!   total; for data whose actions do not carry a clean command. A sustained fall is needed
//!   because contact squeezes open fingers too: in a cream-cheese demo the opening fell 6 mm in
//!   single steps of up to 2 mm during the descent, 18 steps before the close command, while a
//!   real closing falls 8 mm over its first three steps. On 95 expert demos (bowls, cream cheese)
//!   this rule with 5 mm cuts at the same step as the command rule.
use super::{ApaError, Result};
use serde::{Deserialize, Serialize};

/// Consecutive shrinking steps that make a closing for [`CutRule::GripperQpos`].
pub const CLOSING_STEPS: usize = 3;

/// How the end of the approach is found.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum CutRule {
    #[default]
    GripperAction,
    GripperQpos {
        min_drop: f64,
    },
}

/// End (exclusive) of the approach segment of one demo: the index of the step at which the
/// gripper starts closing. `actions[t][6]` is the gripper command, `gripper[t]` the two finger
/// joint positions observed before step t. Errors (naming `demo`) when the gripper never closes
/// or is closing from the first step, since such a demo has no approach phase to graft.
pub fn approach_end(demo: &str, actions: &[[f32; 7]], gripper: &[[f32; 2]], rule: CutRule) -> Result<usize> {
    let fail = |reason: String| ApaError::Segment { demo: demo.to_string(), reason };
    if actions.is_empty() {
        return Err(fail("the demo has no steps".into()));
    }
    let end = match rule {
        CutRule::GripperAction => {
            if actions[0][6] > 0.0 {
                return Err(fail(
                    "the gripper is commanded closed from the first step, so there is no approach phase".into(),
                ));
            }
            (1..actions.len()).find(|&t| actions[t - 1][6] <= 0.0 && actions[t][6] > 0.0)
        }
        CutRule::GripperQpos { min_drop } => {
            if !(min_drop.is_finite() && min_drop > 0.0) {
                return Err(fail(format!("min_drop {min_drop} must be a positive distance")));
            }
            if gripper.len() < actions.len() {
                return Err(fail(format!("{} gripper rows for {} actions", gripper.len(), actions.len())));
            }
            let width = |t: usize| f64::from(gripper[t][0]) - f64::from(gripper[t][1]);
            let k = CLOSING_STEPS;
            (0..gripper.len().saturating_sub(k))
                .find(|&t| (t..t + k).all(|i| width(i + 1) < width(i)) && width(t) - width(t + k) > min_drop)
        }
    };
    match end {
        Some(0) => Err(fail("the gripper closes at the first step, so there is no approach phase".into())),
        Some(e) => Ok(e),
        None => Err(fail(format!("the gripper never starts closing in {} steps", actions.len()))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn demo(close_at: usize, len: usize) -> (Vec<[f32; 7]>, Vec<[f32; 2]>) {
        let mut a = vec![[0.1, 0.0, -0.2, 0.0, 0.0, 0.0, -1.0]; len];
        let mut g = vec![[0.04, -0.04]; len];
        for step in &mut a[close_at..] {
            step[6] = 1.0;
        }
        // The fingers react during the first closing step and keep closing.
        for (k, t) in (close_at + 1..len).enumerate() {
            let w = (0.04 - 0.002 * (k + 1) as f32).max(0.01);
            g[t] = [w, -w];
        }
        (a, g)
    }

    #[test]
    fn both_rules_find_the_start_of_the_grasp() {
        let (a, g) = demo(37, 60);
        assert_eq!(approach_end("d", &a, &g, CutRule::GripperAction).unwrap(), 37);
        let q = CutRule::GripperQpos { min_drop: 5e-3 };
        assert_eq!(approach_end("d", &a, &g, q).unwrap(), 37);
        // Only the first closing counts (a re-grasp later does not move the cut).
        let mut a2 = a.clone();
        for step in &mut a2[45..50] {
            step[6] = -1.0;
        }
        assert_eq!(approach_end("d", &a2, &g, CutRule::GripperAction).unwrap(), 37);
        // A contact squeeze (a few millimetres in single steps, then steady) is not a closing.
        let mut g2 = g.clone();
        for (t, w) in [(10, 0.0396), (11, 0.0394), (12, 0.0389), (13, 0.0386), (14, 0.0385)] {
            g2[t] = [w, -w];
        }
        for step in &mut g2[15..=37] {
            *step = [0.0385, -0.0385];
        }
        assert_eq!(
            approach_end("d", &a, &g2, CutRule::GripperQpos { min_drop: 1e-3 }).unwrap(),
            9,
            "a low threshold takes the squeeze"
        );
        assert_eq!(approach_end("d", &a, &g2, q).unwrap(), 37);
        // Opening (the width growing) is not a closing.
        let mut g3 = g.clone();
        g3[0] = [0.02, -0.02];
        assert_eq!(approach_end("d", &a, &g3, q).unwrap(), 37);
    }

    #[test]
    fn demos_without_an_approach_are_errors_naming_the_demo() {
        let (a, g) = demo(60, 60);
        let e = approach_end("bowl/demo_3", &a, &g, CutRule::GripperAction).unwrap_err().to_string();
        assert!(e.contains("bowl/demo_3") && e.contains("never"), "{e}");
        let (a, g) = demo(0, 10);
        assert!(approach_end("d", &a, &g, CutRule::GripperAction).unwrap_err().to_string().contains("first step"));
        assert!(approach_end("d", &[], &[], CutRule::GripperAction).is_err());
        let (a, g) = demo(5, 10);
        assert!(approach_end("d", &a, &g, CutRule::GripperQpos { min_drop: 0.0 }).is_err());
        assert!(approach_end("d", &a, &g[..3], CutRule::GripperQpos { min_drop: 5e-3 }).is_err());
    }
}
