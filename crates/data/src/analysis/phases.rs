//! When has a rollout finished the target-approaching phase? The paper (§III-D) says: when "the
//! robot's end-effector reaches the immediate vicinity of the primary object". We make that a
//! documented, configurable rule over what the simulator reports each step:
//!
//! - the gripper centre is within `margin` of the primary object itself: of the axis-aligned box
//!   around its collision geoms (0 inside it), which the simulator measures once per episode
//!   after the settle steps (`sim::Env::object_extent`) and which moves with the object's origin
//!   ([`ObjectBox`]); or
//! - the primary object has moved more than `displacement` from where it stood after the
//!   settle steps (the policy reached it and pushed, knocked or lifted it).
//!
//! Defaults: 0.05 m and 0.02 m. The box makes "vicinity" mean the same for every object: the
//! earlier rule (a 7 cm cylinder around the origin reaching 20 cm above it, sized for the wine
//! bottle's neck) latched on the cream cheese (1.8 cm tall) at step 15–16 while the expert began
//! its grasp at step 47–48. That rule is still read from eval directories written before
//! ([`ApproachRule::Radius`]) so they keep comparing equal to themselves.
//!
//! The tracker also keeps what any other margin would have decided ([`ApproachTracker::
//! closest`], [`ApproachTracker::moved_at`]), so a report can show how the phase split moves
//! with the threshold ([`reached_with_margin`]). `vla eval --policy expert` validates the rule:
//! every successful expert rollout must have reached the approach phase, before its grasp.
use serde::{Deserialize, Serialize};

/// The box around an object's collision geoms, as offsets (m) from its origin along the world
/// axes.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ObjectBox {
    pub lo: [f64; 3],
    pub hi: [f64; 3],
}

impl ObjectBox {
    /// A point-sized box at the origin (distance = distance to the origin).
    pub const POINT: ObjectBox = ObjectBox { lo: [0.0; 3], hi: [0.0; 3] };

    /// Distance (m) from `p` to this box placed at the object origin `origin` (0 inside it).
    pub fn distance(&self, origin: [f64; 3], p: [f64; 3]) -> f64 {
        (0..3)
            .map(|i| (origin[i] + self.lo[i] - p[i]).max(p[i] - origin[i] - self.hi[i]).max(0.0).powi(2))
            .sum::<f64>()
            .sqrt()
    }
}

/// The vicinity rule: the object's own box plus a margin (the default), or the fixed cylinder
/// older eval directories were written with.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum ApproachRule {
    Box(BoxRule),
    Radius(RadiusRule),
}

/// Near when the gripper centre is within `margin` of the object's box.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BoxRule {
    pub margin: f64,
    pub displacement: f64,
}

/// Near when within `radius_xy` of the origin horizontally and from `below` under to `above`
/// over it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RadiusRule {
    pub radius_xy: f64,
    pub below: f64,
    pub above: f64,
    pub displacement: f64,
}

impl Default for ApproachRule {
    fn default() -> Self {
        ApproachRule::Box(BoxRule { margin: 0.05, displacement: 0.02 })
    }
}

/// The margins a report shows the phase split at, beside the rule's own.
pub const SENSITIVITY_MARGINS: [f64; 3] = [0.03, 0.05, 0.10];

impl ApproachRule {
    /// Is the gripper centre `ee` in the vicinity of the object at `obj` with box `bx`?
    pub fn near(&self, ee: [f64; 3], obj: [f64; 3], bx: &ObjectBox) -> bool {
        match self {
            ApproachRule::Box(r) => bx.distance(obj, ee) <= r.margin,
            ApproachRule::Radius(r) => {
                let dxy = ((ee[0] - obj[0]).powi(2) + (ee[1] - obj[1]).powi(2)).sqrt();
                let dz = ee[2] - obj[2];
                dxy <= r.radius_xy && dz >= -r.below && dz <= r.above
            }
        }
    }

    pub fn displacement(&self) -> f64 {
        match self {
            ApproachRule::Box(r) => r.displacement,
            ApproachRule::Radius(r) => r.displacement,
        }
    }
}

impl std::fmt::Display for ApproachRule {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ApproachRule::Box(r) => write!(
                f,
                "gripper within {:.0} cm of the primary object's collision box, or the object moved > {:.0} cm",
                r.margin * 100.0,
                r.displacement * 100.0
            ),
            ApproachRule::Radius(r) => write!(
                f,
                "gripper within {:.0} cm of the object's origin horizontally, {:.0} cm under to {:.0} cm over it, or the object moved > {:.0} cm",
                r.radius_xy * 100.0,
                r.below * 100.0,
                r.above * 100.0,
                r.displacement * 100.0
            ),
        }
    }
}

/// Whether a rollout whose gripper came within `closest` (m) of the object's box while it stood
/// still, and whose object moved at `moved_at`, reached the approach phase under `margin`.
pub fn reached_with_margin(closest: f64, moved_at: Option<usize>, margin: f64) -> bool {
    moved_at.is_some() || closest <= margin
}

/// Follows one rollout step by step.
#[derive(Debug, Clone)]
pub struct ApproachTracker {
    rule: ApproachRule,
    bx: ObjectBox,
    start: Option<[f64; 3]>,
    reached_at: Option<usize>,
    moved_at: Option<usize>,
    closest: f64,
}

impl ApproachTracker {
    /// `bx`: the primary object's box ([`ObjectBox::POINT`] when the rule does not use it).
    pub fn new(rule: ApproachRule, bx: ObjectBox) -> Self {
        Self { rule, bx, start: None, reached_at: None, moved_at: None, closest: f64::INFINITY }
    }

    /// Feeds the state after control step `step`; returns whether the approach has been reached.
    pub fn update(&mut self, step: usize, ee: [f64; 3], obj: [f64; 3]) -> bool {
        let start = *self.start.get_or_insert(obj);
        if self.moved_at.is_none() {
            self.closest = self.closest.min(self.bx.distance(obj, ee));
            let moved =
                ((obj[0] - start[0]).powi(2) + (obj[1] - start[1]).powi(2) + (obj[2] - start[2]).powi(2)).sqrt();
            if moved > self.rule.displacement() {
                self.moved_at = Some(step);
            }
        }
        if self.reached_at.is_none() && (self.moved_at.is_some() || self.rule.near(ee, obj, &self.bx)) {
            self.reached_at = Some(step);
        }
        self.reached_at.is_some()
    }

    pub fn reached_at(&self) -> Option<usize> {
        self.reached_at
    }

    /// The step the object first stood more than `displacement` from its start.
    pub fn moved_at(&self) -> Option<usize> {
        self.moved_at
    }

    /// The gripper's smallest distance (m) to the object's box up to the step it moved.
    pub fn closest(&self) -> f64 {
        self.closest
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const CHEESE: ObjectBox = ObjectBox { lo: [-0.041, -0.021, -0.009], hi: [0.041, 0.021, 0.009] };
    const BOWL: ObjectBox = ObjectBox { lo: [-0.053, -0.054, 0.002], hi: [0.054, 0.053, 0.052] };
    const BOTTLE: ObjectBox = ObjectBox { lo: [-0.022, -0.022, 0.001], hi: [0.021, 0.022, 0.158] };

    #[test]
    fn distance_to_a_box() {
        let o = [0.1, 0.2, 0.9];
        assert_eq!(CHEESE.distance(o, o), 0.0, "the origin");
        assert!(CHEESE.distance(o, [0.141, 0.221, 0.909]) < 1e-12, "a corner");
        assert!((CHEESE.distance(o, [0.1, 0.2, 0.959]) - 0.05).abs() < 1e-12, "5 cm above the top");
        assert!((CHEESE.distance(o, [0.171, 0.261, 0.905]) - 0.05).abs() < 1e-12, "3-4-5 beside an edge");
        assert!((ObjectBox::POINT.distance(o, [0.1, 0.2, 1.0]) - 0.1).abs() < 1e-12);
    }

    #[test]
    fn the_box_rule_means_the_same_for_every_object() {
        let r = ApproachRule::default();
        let o = [0.0, 0.3, 0.9];
        assert!(r.near([0.0, 0.355, 0.92], o, &BOWL), "bowl rim grasp");
        assert!(r.near([0.0, 0.3, 1.02], o, &BOTTLE), "bottle neck grasp");
        assert!(r.near([0.0, 0.3, 0.915], o, &CHEESE), "cheese grasp, 0.6 cm above its top");
        // 10 cm above the cheese's top: the old cylinder said near, the box rule does not.
        let high = [0.0, 0.3, 1.009];
        assert!(!r.near(high, o, &CHEESE));
        let old = ApproachRule::Radius(RadiusRule { radius_xy: 0.07, below: 0.05, above: 0.20, displacement: 0.02 });
        assert!(old.near(high, o, &CHEESE));
        assert!(!r.near([-0.2, 0.0, 1.18], o, &BOWL), "start pose");
        assert!(!r.near([0.12, 0.3, 0.92], o, &BOWL), "6.6 cm beside the bowl's rim");
    }

    #[test]
    fn old_and_new_rules_parse_and_unknown_fields_are_refused() {
        let old: ApproachRule =
            serde_json::from_str(r#"{"radius_xy":0.07,"below":0.05,"above":0.2,"displacement":0.02}"#).unwrap();
        assert!(matches!(old, ApproachRule::Radius(_)));
        let new: ApproachRule =
            serde_json::from_str(&serde_json::to_string(&ApproachRule::default()).unwrap()).unwrap();
        assert_eq!(new, ApproachRule::default());
        assert!(serde_json::from_str::<ApproachRule>(r#"{"margin":0.05,"displacement":0.02,"x":1}"#).is_err());
    }

    #[test]
    fn tracker_latches_the_first_step_and_sees_displacement() {
        let mut t = ApproachTracker::new(ApproachRule::default(), CHEESE);
        assert!(!t.update(0, [-0.2, 0.0, 1.18], [0.0, 0.3, 0.9]));
        assert!(!t.update(1, [-0.1, 0.1, 1.1], [0.0, 0.3, 0.9]));
        // knocked 3 cm without the gripper being near by the rule
        assert!(t.update(2, [-0.1, 0.2, 1.1], [0.0, 0.33, 0.9]));
        assert!(t.update(3, [-0.5, 0.0, 1.5], [0.0, 0.33, 0.9]));
        assert_eq!((t.reached_at(), t.moved_at()), (Some(2), Some(2)));
    }

    #[test]
    fn the_closest_distance_decides_every_other_margin() {
        let o = [0.0, 0.3, 0.9];
        let mut t = ApproachTracker::new(ApproachRule::default(), CHEESE);
        for (s, z) in [1.2, 1.05, 0.989, 1.1].into_iter().enumerate() {
            t.update(s, [0.0, 0.3, z], o);
        }
        assert_eq!(t.reached_at(), None, "8 cm above the top is not within 5 cm");
        assert!((t.closest() - 0.08).abs() < 1e-9, "{}", t.closest());
        assert!(!reached_with_margin(t.closest(), t.moved_at(), 0.05));
        assert!(reached_with_margin(t.closest(), t.moved_at(), 0.10));
        assert!(reached_with_margin(1.0, Some(7), 0.03), "a moved object counts at any margin");
    }
}
