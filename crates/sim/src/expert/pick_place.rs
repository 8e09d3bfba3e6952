//! Pick-and-place: grasp an object at a per-object offset and orientation, lift it to a carry
//! height, carry it over the target (an object or a region site), lower it until its origin sits
//! at a per-task offset from the target's, open and back away.
//!
//! Everything is computed from live poses when each phase starts (the descent onto the object and
//! onto the target re-targets every step), and the object's offset in the hand is measured after
//! the lift, so a grasp a few millimetres off still releases in the right place. A lift that leaves
//! the object behind triggers one re-grasp.
use super::controller::{add, grasp_orientation, sub, CLOSE, OPEN};
use super::noise::Jitter;
use super::waypoint::{Skill, Waypoint};
use crate::env::Env;
use crate::error::Result;
use crate::obs::Observation;
use nalgebra::UnitQuaternion;

/// Per-task parameters of a pick-and-place.
#[derive(Debug, Clone)]
pub struct PickPlace {
    pub object: String,
    pub target: String,
    /// End-effector grasp point relative to the object's origin (world frame).
    pub grasp_offset: [f64; 3],
    /// Gripper yaw at the grasp (radians; 0 = fingers close along world y).
    pub grasp_yaw: f64,
    /// Hover this far above the grasp point before the final descent.
    pub hover: f64,
    /// Lowest end-effector z while travelling to the object (clears its neighbours).
    pub approach_z: f64,
    /// End-effector z while carrying.
    pub carry_z: f64,
    /// Orientation while carrying and releasing: (yaw, pitch) in radians; `None` keeps the grasp's.
    pub place_orientation: Option<(f64, f64)>,
    /// Where the object's origin should be, relative to the target's, when the gripper opens.
    pub release_offset: [f64; 3],
    /// After opening, re-centre the open fingers on the object before backing off: a tall object
    /// released in a narrow container tilts against one finger and is dragged up with it.
    pub clear_after_release: bool,
    /// The farthest +x the hand can reach in the placing orientation: carry and lowering targets
    /// are clamped to it, so a target out of reach does not leave an x error that starves the
    /// y and z motion (the translation action keeps the error's direction).
    pub max_ee_x: Option<f64>,
    /// Move this far (relative) after opening, before rising.
    pub retreat: [f64; 3],
    /// Rise this far after the retreat.
    pub rise: f64,
    /// Noise amplitudes: grasp point (xy, z), release point (xy, z), heights, speed spread.
    pub noise: PickNoise,
}

#[derive(Debug, Clone, Copy)]
pub struct PickNoise {
    pub grasp_xy: f64,
    pub grasp_z: f64,
    pub release_xy: f64,
    pub release_z: f64,
    pub height: f64,
    pub speed_spread: f64,
}

impl Default for PickNoise {
    fn default() -> Self {
        Self { grasp_xy: 0.003, grasp_z: 0.002, release_xy: 0.005, release_z: 0.005, height: 0.02, speed_spread: 0.3 }
    }
}

impl PickPlace {
    /// A pick-and-place with the defaults of a top-down grasp; the registry tunes the rest.
    pub fn new(object: &str, target: &str) -> Self {
        Self {
            object: object.to_string(),
            target: target.to_string(),
            grasp_offset: [0.0, 0.0, 0.005],
            grasp_yaw: 0.0,
            hover: 0.08,
            approach_z: 0.0,
            carry_z: 1.10,
            place_orientation: None,
            release_offset: [0.0, 0.0, 0.03],
            clear_after_release: false,
            max_ee_x: None,
            retreat: [0.0, 0.0, 0.0],
            rise: 0.08,
            noise: PickNoise::default(),
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Stage {
    Approach,
    Hover,
    Descend,
    Close,
    Lift,
    Orient,
    Carry,
    Lower,
    Open,
    Clear,
    Retreat,
    Rise,
    Done,
}

/// The running state of one pick-and-place episode.
pub struct PickPlaceSkill {
    p: PickPlace,
    stage: Stage,
    grasp_rot: UnitQuaternion<f64>,
    place_rot: UnitQuaternion<f64>,
    grasp_offset: [f64; 3],
    release_offset: [f64; 3],
    carry_z: f64,
    speed: f64,
    object_z_at_grasp: f64,
    regrasps: usize,
    release_at: [f64; 3],
    /// The object's offset from the hand when the lowering began.
    held: [f64; 3],
}

/// Re-grasps allowed after a failed lift.
const MAX_REGRASPS: usize = 1;

impl PickPlaceSkill {
    pub fn new(p: PickPlace, jitter: &mut Jitter) -> Self {
        let n = p.noise;
        let grasp_offset = add(p.grasp_offset, [jitter.sym(n.grasp_xy), jitter.sym(n.grasp_xy), jitter.sym(n.grasp_z)]);
        let release_offset =
            add(p.release_offset, [jitter.sym(n.release_xy), jitter.sym(n.release_xy), jitter.sym(n.release_z)]);
        let grasp_rot = grasp_orientation(p.grasp_yaw + jitter.sym(0.03), 0.0);
        let place_rot = match p.place_orientation {
            Some((yaw, pitch)) => grasp_orientation(yaw + jitter.sym(0.02), pitch),
            None => grasp_rot,
        };
        let carry_z = p.carry_z + jitter.range(0.0, n.height);
        let speed = jitter.speed(1.0, n.speed_spread);
        Self {
            p,
            stage: Stage::Approach,
            grasp_rot,
            place_rot,
            grasp_offset,
            release_offset,
            carry_z,
            speed,
            object_z_at_grasp: 0.0,
            regrasps: 0,
            release_at: [0.0; 3],
            held: [0.0; 3],
        }
    }

    /// True (and a re-grasp is due) when the lift left the object near where it was grasped.
    fn lift_failed(&mut self, env: &mut dyn Env) -> Result<bool> {
        let z = env.object_pose(&self.p.object)?.pos[2];
        let failed = z < self.object_z_at_grasp + 0.03 && self.regrasps < MAX_REGRASPS;
        if failed {
            tracing::debug!(object = %self.p.object, "lift left the object behind; re-grasping");
            self.regrasps += 1;
            self.stage = Stage::Approach;
        }
        Ok(failed)
    }

    /// `p` with x clamped to the hand's reach in the placing orientation.
    fn reachable(&self, p: [f64; 3]) -> [f64; 3] {
        match self.p.max_ee_x {
            Some(m) if p[0] > m => [m, p[1], p[2]],
            _ => p,
        }
    }

    fn regrasp(&self, ee: [f64; 3]) -> Waypoint {
        Waypoint::hold("regrasp-open", ee, self.grasp_rot, OPEN, 8)
    }
}

impl PickPlaceSkill {
    /// Approach, hover, descend onto the object and close: the grasp, re-targeted every step.
    fn pick(&mut self, env: &mut dyn Env, ee: [f64; 3], j: &mut Jitter) -> Result<Waypoint> {
        let (n, fast) = (self.p.noise, self.speed);
        Ok(match self.stage {
            Stage::Approach => {
                // Travel high over the grasp point (never lower than where we are or approach_z).
                let obj = env.object_pose(&self.p.object)?.pos;
                let g = add(obj, self.grasp_offset);
                let z =
                    (g[2] + self.p.hover + j.range(0.0, n.height)).max(self.p.approach_z).max(ee[2].min(self.carry_z));
                self.stage = Stage::Hover;
                Waypoint::to("approach", [g[0], g[1], z], self.grasp_rot, OPEN).speed(fast).tol(0.02, 0.1).wobble(0.05)
            }
            Stage::Hover => {
                let obj = env.object_pose(&self.p.object)?.pos;
                let g = add(obj, self.grasp_offset);
                self.stage = Stage::Descend;
                Waypoint::to("hover", [g[0], g[1], g[2] + self.p.hover], self.grasp_rot, OPEN)
                    .speed(fast)
                    .tol(0.01, 0.05)
            }
            Stage::Descend => {
                self.stage = Stage::Close;
                let obj = env.object_pose(&self.p.object)?.pos;
                Waypoint::to("descend", add(obj, self.grasp_offset), self.grasp_rot, OPEN)
                    .follow(&self.p.object, self.grasp_offset)
                    .speed(0.5 * fast)
                    .tol(0.004, 0.05)
                    .steps(0, 80)
            }
            Stage::Close => {
                self.object_z_at_grasp = env.object_pose(&self.p.object)?.pos[2];
                self.stage = Stage::Lift;
                Waypoint::hold("close", ee, self.grasp_rot, CLOSE, j.count(12, 16))
            }
            _ => unreachable!("pick is called in the grasp stages only"),
        })
    }

    /// Lift, turn to the placing orientation, carry over the target and lower onto it; a lift
    /// that left the object behind turns into a re-grasp.
    fn carry(&mut self, env: &mut dyn Env, ee: [f64; 3]) -> Result<Option<Waypoint>> {
        let fast = self.speed;
        let w = match self.stage {
            Stage::Lift => {
                self.stage = if self.p.place_orientation.is_some() { Stage::Orient } else { Stage::Carry };
                Waypoint::to("lift", [ee[0], ee[1], self.carry_z], self.grasp_rot, CLOSE)
                    .speed(0.8 * fast)
                    .tol(0.02, 0.1)
            }
            Stage::Orient => {
                // Turn the hand (and the object in it) to the placing orientation at carry height.
                self.stage = Stage::Carry;
                if self.lift_failed(env)? {
                    return Ok(Some(self.regrasp(ee)));
                }
                Waypoint::to("orient", [ee[0], ee[1], self.carry_z], self.place_rot, CLOSE)
                    .speed(0.5)
                    .rot_speed(0.6 * fast)
                    .tol(0.02, 0.06)
                    .steps(0, 80)
                    .integral()
            }
            Stage::Carry => {
                if self.lift_failed(env)? {
                    return Ok(Some(self.regrasp(ee)));
                }
                let obj = env.object_pose(&self.p.object)?.pos;
                let held = sub(obj, ee);
                let tgt = env.object_pose(&self.p.target)?.pos;
                let want = self.reachable(sub(add(tgt, self.release_offset), held));
                self.stage = Stage::Lower;
                Waypoint::to("carry", [want[0], want[1], self.carry_z], self.place_rot, CLOSE)
                    .speed(fast)
                    .tol(0.015, 0.08)
                    .steps(0, 200)
                    .wobble(0.05)
                    .integral()
            }
            Stage::Lower => {
                let obj = env.object_pose(&self.p.object)?.pos;
                let held = sub(obj, ee);
                self.held = held;
                let off = sub(self.release_offset, held);
                let tgt = env.object_pose(&self.p.target)?.pos;
                self.stage = Stage::Open;
                let goal = add(tgt, off);
                let reach = self.reachable(goal);
                let w = Waypoint::to("lower", reach, self.place_rot, CLOSE);
                // Follow a moving target; a clamped goal stays put (only fixtures are out of reach).
                let w = if reach == goal { w.follow(&self.p.target, off) } else { w };
                w.speed(0.5 * fast).tol(0.006, 0.06).steps(0, 120).integral()
            }
            _ => unreachable!("carry is called in the carrying stages only"),
        };
        Ok(Some(w))
    }

    /// Open, re-centre on the object (when asked), back away and rise.
    fn release(&mut self, env: &mut dyn Env, obs: &Observation, j: &mut Jitter) -> Result<Option<Waypoint>> {
        let (ee, fast) = (obs.ee_pos, self.speed);
        let w = match self.stage {
            Stage::Open => {
                self.release_at = ee;
                self.stage = Stage::Clear;
                Waypoint::hold("open", ee, self.place_rot, OPEN, j.count(12, 16))
            }
            Stage::Clear => {
                self.stage = Stage::Retreat;
                if !self.p.clear_after_release {
                    return self.next(env, obs, j);
                }
                let obj = env.object_pose(&self.p.object)?.pos;
                let at = [obj[0] - self.held[0], obj[1] - self.held[1], ee[2]];
                self.release_at = at;
                Waypoint::to("clear", at, self.place_rot, OPEN).speed(0.3).tol(0.003, 0.1).steps(0, 20)
            }
            Stage::Retreat => {
                self.stage = Stage::Rise;
                if self.p.retreat == [0.0; 3] {
                    return self.next(env, obs, j);
                }
                Waypoint::to("retreat", add(self.release_at, self.p.retreat), self.place_rot, OPEN)
                    .speed(0.5 * fast)
                    .tol(0.01, 0.1)
                    .steps(0, 60)
                    .integral()
            }
            Stage::Rise => {
                self.stage = Stage::Done;
                Waypoint::to("rise", [ee[0], ee[1], ee[2] + self.p.rise], self.place_rot, OPEN)
                    .speed(0.6 * fast)
                    .tol(0.015, 0.2)
                    .steps(0, 40)
            }
            _ => unreachable!("release is called in the releasing stages only"),
        };
        Ok(Some(w))
    }
}

impl Skill for PickPlaceSkill {
    fn next(&mut self, env: &mut dyn Env, obs: &Observation, j: &mut Jitter) -> Result<Option<Waypoint>> {
        let ee = obs.ee_pos;
        if tracing::enabled!(tracing::Level::DEBUG) {
            let (o, t) = (env.object_pose(&self.p.object)?, env.object_pose(&self.p.target)?.pos);
            tracing::debug!(stage = ?self.stage, ee = ?ee, object = ?o.pos, object_quat = ?o.quat_wxyz, target = ?t, "pick-place phase");
        }
        match self.stage {
            Stage::Approach | Stage::Hover | Stage::Descend | Stage::Close => self.pick(env, ee, j).map(Some),
            Stage::Lift | Stage::Orient | Stage::Carry | Stage::Lower => self.carry(env, ee),
            Stage::Open | Stage::Clear | Stage::Retreat | Stage::Rise => self.release(env, obs, j),
            Stage::Done => Ok(None),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn targets_beyond_the_reach_are_clamped_in_x_only() {
        let mut p = PickPlace::new("bottle", "rack");
        let free = PickPlaceSkill::new(p.clone(), &mut Jitter::new(0));
        assert_eq!(free.reachable([0.3, -0.2, 1.1]), [0.3, -0.2, 1.1]);
        p.max_ee_x = Some(-0.16);
        let s = PickPlaceSkill::new(p, &mut Jitter::new(0));
        assert_eq!(s.reachable([-0.14, -0.2, 1.1]), [-0.16, -0.2, 1.1]);
        assert_eq!(s.reachable([-0.17, -0.2, 1.1]), [-0.17, -0.2, 1.1]);
    }
}
