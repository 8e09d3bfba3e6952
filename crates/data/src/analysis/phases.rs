//! When has a rollout finished the target-approaching phase? The paper (§III-D) says: when "the
//! robot's end-effector reaches the immediate vicinity of the primary object". We make that a
//! documented, configurable rule over what the simulator reports each step:
//!
//! - the gripper centre is within `radius_xy` of the primary object's origin horizontally and
//!   between `below` under and `above` over it vertically (a grasp pose for every Core object:
//!   bowl rims are ~5.5 cm off the origin, the wine bottle's neck ~12 cm above it), or
//! - the primary object has moved more than `displacement` from where it stood after the
//!   settle steps (the policy reached it and pushed, knocked or lifted it).
//!
//! Defaults: 0.07 m, 0.05 m, 0.20 m, 0.02 m. `vla eval --policy expert` validates the rule: every
//! successful expert rollout must have reached the approach phase, before its grasp.
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ApproachRule {
    pub radius_xy: f64,
    pub below: f64,
    pub above: f64,
    pub displacement: f64,
}

impl Default for ApproachRule {
    fn default() -> Self {
        Self { radius_xy: 0.07, below: 0.05, above: 0.20, displacement: 0.02 }
    }
}

impl ApproachRule {
    /// Is the gripper centre in the object's vicinity?
    pub fn near(&self, ee: [f64; 3], obj: [f64; 3]) -> bool {
        let dxy = ((ee[0] - obj[0]).powi(2) + (ee[1] - obj[1]).powi(2)).sqrt();
        let dz = ee[2] - obj[2];
        dxy <= self.radius_xy && dz >= -self.below && dz <= self.above
    }
}

/// Follows one rollout step by step.
#[derive(Debug, Clone)]
pub struct ApproachTracker {
    rule: ApproachRule,
    start: Option<[f64; 3]>,
    reached_at: Option<usize>,
}

impl ApproachTracker {
    pub fn new(rule: ApproachRule) -> Self {
        Self { rule, start: None, reached_at: None }
    }

    /// Feeds the state after control step `step`; returns whether the approach has been reached.
    pub fn update(&mut self, step: usize, ee: [f64; 3], obj: [f64; 3]) -> bool {
        let start = *self.start.get_or_insert(obj);
        if self.reached_at.is_none() {
            let moved =
                ((obj[0] - start[0]).powi(2) + (obj[1] - start[1]).powi(2) + (obj[2] - start[2]).powi(2)).sqrt();
            if self.rule.near(ee, obj) || moved > self.rule.displacement {
                self.reached_at = Some(step);
            }
        }
        self.reached_at.is_some()
    }

    pub fn reached_at(&self) -> Option<usize> {
        self.reached_at
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vicinity_rule() {
        let r = ApproachRule::default();
        let obj = [0.0, 0.3, 0.9];
        assert!(r.near([0.0, 0.355, 0.92], obj), "bowl rim grasp");
        assert!(r.near([0.0, 0.3, 1.02], obj), "bottle neck grasp");
        assert!(!r.near([0.0, 0.3, 1.2], obj), "high above");
        assert!(!r.near([-0.2, 0.0, 1.18], obj), "start pose");
        assert!(!r.near([0.1, 0.3, 0.9], obj), "10 cm to the side");
    }

    #[test]
    fn tracker_latches_the_first_step_and_sees_displacement() {
        let mut t = ApproachTracker::new(ApproachRule::default());
        assert!(!t.update(0, [-0.2, 0.0, 1.18], [0.0, 0.3, 0.9]));
        assert!(!t.update(1, [-0.1, 0.1, 1.1], [0.0, 0.3, 0.9]));
        // knocked 3 cm without the gripper being near by the rule
        assert!(t.update(2, [-0.1, 0.2, 1.1], [0.0, 0.33, 0.9]));
        assert!(t.update(3, [-0.5, 0.0, 1.5], [0.0, 0.33, 0.9]));
        assert_eq!(t.reached_at(), Some(2));
    }
}
