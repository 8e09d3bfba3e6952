//! Pushing a plate into a table region with the closed gripper (LIBERO-Goal "push the plate to the
//! front of the stove").
//!
//! The plate is a disc with a rim; the closed fingers are lowered into its centre, just above the
//! table, and drag it by the inner rim in two legs: first along +y (keeping clear, in x, of an
//! obstacle such as the cream cheese next to the straight path), then, after lifting, re-centring
//! and lowering again, along −x into the region. Each leg ends when the live plate position passes
//! the goal coordinate, not when the hand gets somewhere.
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
    /// End-effector z target relative to the object's origin while pushing. Below the plate's floor
    /// (top at origin + 0.006), so the closed fingertips press on it and drag the plate by friction
    /// as well as by the rim; with a weak press they slide over the floor and ride up the sloped rim.
    pub push_dz: f64,
    /// Object y at which the first leg ends, relative to the region centre.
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
            push_dz: 0.005,
            leg1_dy: 0.025,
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

/// The running state of one push episode.
pub struct PushSkill {
    p: Push,
    stage: Stage,
    rot: UnitQuaternion<f64>,
    speed: f64,
    push_dz: f64,
    leg1_y: f64,
    leg2_x: f64,
    keep_x: f64,
}

impl PushSkill {
    pub fn new(p: Push, j: &mut Jitter) -> Self {
        Self {
            stage: Stage::Approach,
            rot: grasp_orientation(j.sym(0.05), 0.0),
            speed: j.speed(0.4, 0.25),
            push_dz: p.push_dz + j.sym(0.001),
            leg1_y: p.leg1_dy + j.sym(0.006),
            leg2_x: p.leg2_dx + j.sym(0.008),
            keep_x: 0.0,
            p,
        }
    }
}

impl Skill for PushSkill {
    fn next(&mut self, env: &mut dyn Env, obs: &Observation, j: &mut Jitter) -> Result<Option<Waypoint>> {
        let ee = obs.ee_pos;
        let plate = env.object_pose(&self.p.object)?.pos;
        let region = env.object_pose(&self.p.region)?.pos;
        let low = plate[2] + self.push_dz;
        let w = match self.stage {
            Stage::Approach => {
                self.stage = Stage::Descend;
                let z = plate[2] + 0.10 + j.range(0.0, 0.03);
                Waypoint::to("approach", [plate[0], plate[1], z], self.rot, CLOSE).speed(j.speed(1.0, 0.3)).tol(0.01, 0.05).wobble(0.05)
            }
            Stage::Descend => {
                self.stage = Stage::Leg1;
                Waypoint::to("descend", [plate[0], plate[1], low], self.rot, CLOSE)
                    .follow(&self.p.object, [0.0, 0.0, self.push_dz])
                    .speed(0.5)
                    .tol(0.004, 0.05)
                    .steps(0, 60)
            }
            Stage::Leg1 => {
                self.stage = Stage::Lift;
                self.keep_x = match &self.p.avoid {
                    Some((name, clearance)) => {
                        let o = env.object_pose(name)?.pos;
                        plate[0].max(o[0] + clearance + j.range(0.0, 0.01))
                    }
                    None => plate[0],
                };
                let goal_y = region[1] + self.leg1_y;
                Waypoint::to("push-y", [self.keep_x, goal_y + 0.08, low], self.rot, CLOSE)
                    .until(&self.p.object, 1, goal_y, true)
                    .speed(self.speed)
                    .tol(0.0, f64::INFINITY)
                    .steps(0, 160)
            }
            Stage::Lift => {
                self.stage = Stage::Recentre;
                Waypoint::to("lift", [ee[0], ee[1], low + self.p.lift], self.rot, CLOSE).speed(0.6).tol(0.01, 0.1).steps(0, 30)
            }
            Stage::Recentre => {
                self.stage = Stage::Descend2;
                Waypoint::to("recentre", [plate[0], plate[1], low + self.p.lift], self.rot, CLOSE).speed(0.6).tol(0.006, 0.1).steps(0, 40)
            }
            Stage::Descend2 => {
                self.stage = Stage::Leg2;
                Waypoint::to("descend", [plate[0], plate[1], low], self.rot, CLOSE)
                    .follow(&self.p.object, [0.0, 0.0, self.push_dz])
                    .speed(0.5)
                    .tol(0.004, 0.05)
                    .steps(0, 60)
            }
            Stage::Leg2 => {
                self.stage = Stage::Rise;
                let goal_x = region[0] + self.leg2_x;
                Waypoint::to("push-x", [goal_x - 0.08, plate[1], low], self.rot, CLOSE)
                    .until(&self.p.object, 0, goal_x, false)
                    .speed(self.speed)
                    .tol(0.0, f64::INFINITY)
                    .steps(0, 160)
            }
            Stage::Rise => {
                self.stage = Stage::Done;
                Waypoint::to("rise", [ee[0], ee[1], ee[2] + 0.08], self.rot, CLOSE).speed(0.6).tol(0.015, 0.2).steps(0, 40)
            }
            Stage::Done => return Ok(None),
        };
        Ok(Some(w))
    }
}
