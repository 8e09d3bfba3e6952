//! Pushing a plate into a table region with the closed gripper (LIBERO-Goal "push the plate to the
//! front of the stove").
//!
//! The plate is a light disc (11.5 g) whose rim is a ring of sloped slabs; the closed fingers are
//! lowered into its centre, fingertips just above the table, and drag it by the inner rim in two
//! legs: first along +y past an obstacle (the cream cheese sits next to the straight path), then,
//! after lifting, re-centring and lowering again, along −x into the region. Measured:
//! - the height must be servoed on its own axis (see `translation_action_split`): with one norm
//!   cap the far horizontal goal squashes the height correction, the hand drifts up ~1 cm while
//!   it moves and the fingers ride over the −x slab;
//! - the second leg needs the fingertips lower (eef 3 mm above the plate's origin) than the first
//!   (8 mm; lower and the +y leg stalls);
//! - the plate drifts sideways in both legs, so each leg steers the cross coordinate back, and
//!   each ends when the live plate position passes the goal
//!   coordinate, not when the hand gets somewhere.
use super::controller::{grasp_orientation, CLOSE};
use super::noise::Jitter;
use super::waypoint::{Skill, Waypoint};
use crate::env::Env;
use crate::error::Result;
use crate::obs::Observation;
use nalgebra::UnitQuaternion;

/// Per-task parameters of a two-leg push.
#[derive(Debug, Clone)]
pub struct Push {
    pub object: String,
    pub region: String,
    /// End-effector height above the object's origin in the first and the second leg.
    pub leg1_dz: f64,
    pub leg2_dz: f64,
    /// Horizontal speeds of the legs (action units).
    pub leg1_speed: f64,
    pub leg2_speed: f64,
    /// Object y at which the first leg ends (and the second leg steers to), from the region centre.
    pub leg1_dy: f64,
    /// Object x at which the second leg ends, relative to the region centre.
    pub leg2_dx: f64,
    /// An object the first leg must pass at a distance: keep the pushed object's x at least
    /// `clearance` above this object's x.
    pub avoid: Option<(String, f64)>,
    /// How high to lift between the legs.
    pub lift: f64,
}

impl Push {
    pub fn new(object: &str, region: &str) -> Self {
        Self {
            object: object.to_string(),
            region: region.to_string(),
            leg1_dz: 0.008,
            leg2_dz: 0.003,
            leg1_speed: 0.5,
            leg2_speed: 0.4,
            leg1_dy: 0.022,
            leg2_dx: 0.0,
            avoid: None,
            lift: 0.04,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Stage {
    Approach,
    Descend,
    Leg1,
    Lift,
    Recentre,
    Descend2,
    Leg2,
    Rise,
    Done,
}

/// How far ahead of the plate the hand's goal is put while pushing (the speed cap sets the pace).
const LEAD: f64 = 0.2;

/// The running state of one push episode.
pub struct PushSkill {
    p: Push,
    stage: Stage,
    rot: UnitQuaternion<f64>,
    speed1: f64,
    speed2: f64,
    dz1: f64,
    dz2: f64,
    leg1_y: f64,
    leg2_x: f64,
}

impl PushSkill {
    pub fn new(p: Push, j: &mut Jitter) -> Self {
        Self {
            stage: Stage::Approach,
            rot: grasp_orientation(j.sym(0.05), 0.0),
            speed1: j.speed(p.leg1_speed, 0.15),
            speed2: j.speed(p.leg2_speed, 0.15),
            dz1: p.leg1_dz + j.sym(0.001),
            dz2: p.leg2_dz + j.sym(0.001),
            leg1_y: p.leg1_dy + j.sym(0.003),
            leg2_x: p.leg2_dx + j.sym(0.005),
            p,
        }
    }
}

impl PushSkill {
    /// The first leg: push along y to the region's goal line, the hand behind the plate, x
    /// kept clear of the obstacle (`avoid`).
    fn push_y(&self, env: &mut dyn Env, plate: [f64; 3], region: [f64; 3], j: &mut Jitter) -> Result<Waypoint> {
        let obj = &self.p.object;
        let keep_x = match &self.p.avoid {
            Some((name, clearance)) => plate[0].max(env.object_pose(name)?.pos[0] + clearance + j.range(0.0, 0.005)),
            None => plate[0],
        };
        let goal_y = region[1] + self.leg1_y;
        // x goal mirrors the plate's drift about keep_x; y leads the plate; z tracks it.
        Ok(Waypoint::to("push-y", [keep_x, plate[1] + LEAD, plate[2] + self.dz1], self.rot, CLOSE)
            .follow_affine(obj, [-1.0, 1.0, 1.0], [2.0 * keep_x, LEAD, self.dz1])
            .until(obj, 1, goal_y, true)
            .hold_height()
            .speed(self.speed1)
            .tol(0.0, f64::INFINITY)
            .steps(0, 220))
    }

    /// The second leg: push along x to the region, y held on the first leg's goal line.
    fn push_x(&self, plate: [f64; 3], region: [f64; 3]) -> Waypoint {
        let obj = &self.p.object;
        let goal_x = region[0] + self.leg2_x;
        let goal_y = region[1] + self.leg1_y;
        // x leads the plate; y holds the first leg's goal line (steering against the drift).
        Waypoint::to("push-x", [plate[0] - LEAD, goal_y, plate[2] + self.dz2], self.rot, CLOSE)
            .follow_affine(obj, [1.0, 0.0, 1.0], [-LEAD, goal_y, self.dz2])
            .until(obj, 0, goal_x, false)
            .hold_height()
            .speed(self.speed2)
            .tol(0.0, f64::INFINITY)
            .steps(0, 220)
    }
}

impl Skill for PushSkill {
    fn next(&mut self, env: &mut dyn Env, obs: &Observation, j: &mut Jitter) -> Result<Option<Waypoint>> {
        let ee = obs.ee_pos;
        let plate = env.object_pose(&self.p.object)?.pos;
        let region = env.object_pose(&self.p.region)?.pos;
        let obj = self.p.object.clone();
        let w = match self.stage {
            Stage::Approach => {
                self.stage = Stage::Descend;
                let z = plate[2] + 0.10 + j.range(0.0, 0.03);
                Waypoint::to("approach", [plate[0], plate[1], z], self.rot, CLOSE)
                    .speed(j.speed(1.0, 0.3))
                    .tol(0.01, 0.05)
                    .wobble(0.05)
            }
            Stage::Descend => {
                self.stage = Stage::Leg1;
                Waypoint::to("descend", [plate[0], plate[1], plate[2] + self.dz1], self.rot, CLOSE)
                    .follow(&obj, [0.0, 0.0, self.dz1])
                    .speed(0.5)
                    .tol(0.004, 0.05)
                    .steps(0, 40)
            }
            Stage::Leg1 => {
                self.stage = Stage::Lift;
                self.push_y(env, plate, region, j)?
            }
            Stage::Lift => {
                self.stage = Stage::Recentre;
                Waypoint::to("lift", [ee[0], ee[1], ee[2] + self.p.lift], self.rot, CLOSE)
                    .speed(0.6)
                    .tol(0.01, 0.1)
                    .steps(0, 20)
            }
            Stage::Recentre => {
                self.stage = Stage::Descend2;
                Waypoint::to("recentre", [plate[0], plate[1], plate[2] + 0.05], self.rot, CLOSE)
                    .follow(&obj, [0.0, 0.0, 0.05])
                    .speed(0.6)
                    .tol(0.005, 0.1)
                    .steps(0, 40)
            }
            Stage::Descend2 => {
                self.stage = Stage::Leg2;
                Waypoint::to("descend", [plate[0], plate[1], plate[2] + self.dz2], self.rot, CLOSE)
                    .follow(&obj, [0.0, 0.0, self.dz2])
                    .speed(0.5)
                    .tol(0.004, 0.05)
                    .steps(0, 40)
            }
            Stage::Leg2 => {
                self.stage = Stage::Rise;
                self.push_x(plate, region)
            }
            Stage::Rise => {
                self.stage = Stage::Done;
                Waypoint::to("rise", [ee[0], ee[1], ee[2] + 0.08], self.rot, CLOSE)
                    .speed(0.6)
                    .tol(0.015, 0.2)
                    .steps(0, 30)
            }
            Stage::Done => return Ok(None),
        };
        Ok(Some(w))
    }
}
