//! Laying a bottle on the wine rack (LIBERO-Goal "put the wine bottle on the rack").
//!
//! The goal `On(wine_bottle_1, wine_rack_1_top_region)` holds when the bottle lies horizontal
//! along x on the rack's top boards (tilted 31°, with a lip) with its origin, the base, inside the
//! region's footprint. The hand grasps the neck top-down, lifts, pitches +90° about world y (tool
//! pointing −x, so the base swings toward −x), moves over the rack, lowers, opens and backs off
//! along +x, the tool axis, before rising: backing off toward −x, or rising first, drags the bottle
//! off the boards after a momentary success.
//!
//! This is a [`PickPlace`] with a placing orientation and a retreat; this file holds the geometry.
use super::pick_place::{PickNoise, PickPlace};
use std::f64::consts::FRAC_PI_2;

/// Parameters for laying a top-down-grasped bottle on a rack region.
#[derive(Debug, Clone)]
pub struct RackPlace {
    pub bottle: String,
    pub region: String,
    /// Neck grasp height above the bottle's origin (its base).
    pub neck_height: f64,
    /// End-effector z while carrying and rotating.
    pub carry_z: f64,
    /// The bottle origin's offset from the region centre when the gripper opens. The lowering
    /// stalls on the boards short of x; a y offset under ~-8 mm is what keeps the bottle on them
    /// (measured: -19 mm commanded gave 10/12, -28 mm 15/16).
    pub release_offset: [f64; 3],
    /// The hand's reach in +x with the tool pointing −x (measured: it never passes x ≈ −0.152).
    /// LIBERO re-samples the rack's pose on every reset, official init states included, over
    /// x ∈ [−0.270, −0.250]; with the rack at the +x end the release target lies beyond this
    /// reach, and without the clamp the leftover x error starved the y and z motion, so the
    /// bottle was dropped on the lip (measured: 40/50 without it; 10/10 on inits 0–9 at −0.160,
    /// 9/10 at −0.155). The bottle's base then lands up to ~3 cm short of the region centre in x,
    /// well inside the region's ±0.10 m.
    pub max_ee_x: f64,
    /// How far to back off along +x after opening.
    pub retreat_x: f64,
}

impl RackPlace {
    pub fn new(bottle: &str, region: &str) -> Self {
        Self {
            bottle: bottle.to_string(),
            region: region.to_string(),
            neck_height: 0.12,
            carry_z: 1.30,
            release_offset: [-0.013, -0.028, 0.043],
            max_ee_x: -0.160,
            retreat_x: 0.08,
        }
    }

    /// The equivalent pick-and-place: neck grasp, pitch +90° at carry height, release, retreat +x.
    pub fn to_pick_place(&self) -> PickPlace {
        let mut p = PickPlace::new(&self.bottle, &self.region);
        p.grasp_offset = [0.0, 0.0, self.neck_height];
        p.hover = 0.08;
        p.carry_z = self.carry_z;
        p.place_orientation = Some((0.0, FRAC_PI_2));
        p.release_offset = self.release_offset;
        p.max_ee_x = Some(self.max_ee_x);
        p.retreat = [self.retreat_x, 0.0, 0.0];
        p.rise = 0.08;
        p.noise = PickNoise {
            grasp_xy: 0.002,
            grasp_z: 0.005,
            release_xy: 0.003,
            release_z: 0.003,
            height: 0.02,
            speed_spread: 0.3,
        };
        p
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rack_is_a_pitched_pick_place_with_a_plus_x_retreat() {
        let p = RackPlace::new("wine_bottle_1", "wine_rack_1_top_region").to_pick_place();
        assert_eq!(p.place_orientation, Some((0.0, FRAC_PI_2)));
        assert!(p.retreat[0] > 0.0 && p.retreat[1] == 0.0 && p.retreat[2] == 0.0);
        assert!((p.grasp_offset[2] - 0.12).abs() < 1e-12);
        assert_eq!(p.max_ee_x, Some(-0.160));
    }
}
