//! Articulated fixtures of the LIBERO-Goal kitchen: pulling a cabinet drawer open and turning the
//! stove's knob. Both goals are joint predicates (`Open`: the drawer's slide joint below −0.14 m,
//! its limit being −0.16; `Turnon`: the knob's hinge at 0.5 rad or more, limit 2.1), so the skills
//! grasp the part and move it well past the threshold.
//!
//! Geometry (measured in the simulator, wooden cabinet at yaw π, so its drawers open toward +y):
//! - each drawer's handle is a bar 8.9 cm long along x, 1.6 cm high and deep, standing 1.6 cm out
//!   from the drawer front on two posts. The gap behind it is too narrow for a top-down finger
//!   (the fingers are ~2 cm thick), so the hand turns horizontal (tool pointing into the cabinet,
//!   the fingers closing along z) and pinches the bar from above and below;
//! - the handle moves with the drawer's region site (`wooden_cabinet_1_<level>_region`), so the
//!   site gives the handle's live position and the drawer's opening;
//! - the stove knob is a disc at the stove's origin with a ridge 6.9 cm long along x, 2.5 cm wide
//!   and 4.9 cm tall on top; the top-down fingers (closing along y) straddle the ridge, close, and
//!   the wrist turns counter-clockwise (the hinge's positive sense, about world +z).
use super::controller::{add, grasp_orientation, quat_from_wxyz, top_down, yaw_of, CLOSE, OPEN};
use super::noise::Jitter;
use super::waypoint::{Skill, Waypoint};
use crate::env::Env;
use crate::error::Result;
use crate::obs::Observation;
use nalgebra::{UnitQuaternion, Vector3};
use std::f64::consts::{FRAC_PI_2, PI};

/// Parameters of pulling a drawer open by its handle.
#[derive(Debug, Clone)]
pub struct DrawerPull {
    /// The cabinet fixture (its pose gives the drawer's direction).
    pub cabinet: String,
    /// A site on the drawer (it moves with the drawer).
    pub drawer_site: String,
    /// The handle bar's centre relative to the drawer site, in the cabinet's frame.
    pub handle_offset: [f64; 3],
    /// How far to pull the drawer (m, along its slide; the joint's travel is 0.16).
    pub travel: f64,
    /// How far to back off along the pull direction after letting go.
    pub back_off: f64,
    /// Rise this far after backing off (0: stay at the handle's height).
    pub rise: f64,
}

impl DrawerPull {
    pub fn new(cabinet: &str, drawer_site: &str, handle_offset: [f64; 3]) -> Self {
        Self {
            cabinet: cabinet.to_string(),
            drawer_site: drawer_site.to_string(),
            handle_offset,
            travel: 0.155,
            back_off: 0.08,
            rise: 0.0,
        }
    }
}

/// The handle of a wooden-cabinet drawer relative to that drawer's region site, in the
/// cabinet's frame (measured at yaw π: the bar is 1.03 cm to −x, 10.3 cm toward the handle side
/// and, for the top drawer, 0.2 cm below the site; the middle one 0.65 cm below).
pub const WOODEN_CABINET_TOP_HANDLE: [f64; 3] = [-0.0104, -0.1032, -0.0016];
pub const WOODEN_CABINET_MIDDLE_HANDLE: [f64; 3] = [-0.0104, -0.1032, -0.0065];

/// The hand's grip point sits this far short of the pad centres along the tool axis: the pads are
/// 4 mm behind the grip site (measured top-down), so the grip site goes 4 mm past the bar's centre.
const PAD_BEHIND_GRIP: f64 = 0.004;

#[derive(Debug, Clone, Copy, PartialEq)]
enum DrawerStage {
    Orient,
    Pregrasp,
    Insert,
    Close,
    Pull,
    Open,
    BackOff,
    Rise,
    Done,
}

/// The running state of one drawer pull.
pub struct DrawerPullSkill {
    p: DrawerPull,
    stage: DrawerStage,
    /// Handle offset with this episode's noise (cabinet frame).
    offset: [f64; 3],
    travel: f64,
    standoff: f64,
    speed: f64,
    pull_speed: f64,
    /// Set when the pull starts: the drawer site's position, the pull direction (world, unit).
    start: [f64; 3],
    pull_dir: [f64; 3],
    rot: UnitQuaternion<f64>,
}

impl DrawerPullSkill {
    pub fn new(p: DrawerPull, j: &mut Jitter) -> Self {
        let offset = add(p.handle_offset, [j.sym(0.003), 0.0, j.sym(0.002)]);
        Self {
            stage: DrawerStage::Orient,
            offset,
            travel: p.travel + j.range(0.0, 0.004),
            standoff: 0.08 + j.range(0.0, 0.03),
            speed: j.speed(1.0, 0.3),
            pull_speed: j.speed(0.35, 0.25),
            start: [0.0; 3],
            pull_dir: [0.0, 1.0, 0.0],
            rot: top_down(),
            p,
        }
    }

    /// The cabinet's rotation, the handle's live world position and the pull direction.
    fn handle(&mut self, env: &mut dyn Env) -> Result<([f64; 3], [f64; 3], UnitQuaternion<f64>)> {
        let cab = quat_from_wxyz(env.object_pose(&self.p.cabinet)?.quat_wxyz);
        let site = env.object_pose(&self.p.drawer_site)?.pos;
        let o = cab * Vector3::from(self.offset);
        // The drawer slides along the cabinet's local −y (the handle side).
        let d = cab * Vector3::new(0.0, -1.0, 0.0);
        let d = [d.x, d.y, 0.0];
        let n = (d[0] * d[0] + d[1] * d[1]).sqrt().max(1e-9);
        let dir = [d[0] / n, d[1] / n, 0.0];
        // Tool pointing against the pull (into the cabinet), fingers closing along z: the
        // top-down orientation turned −90° about world x points the tool along −y; the cabinet's
        // yaw beyond π turns it with the cabinet.
        let yaw = yaw_of(&cab) - PI;
        let rot = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw)
            * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), -FRAC_PI_2)
            * top_down();
        Ok(([site[0] + o.x, site[1] + o.y, site[2] + o.z], dir, rot))
    }

    /// Progress along the pull since it began (m).
    fn opened(&self, site: [f64; 3]) -> f64 {
        (site[0] - self.start[0]) * self.pull_dir[0] + (site[1] - self.start[1]) * self.pull_dir[1]
    }
}

/// `p + k · d`.
fn along(p: [f64; 3], d: [f64; 3], k: f64) -> [f64; 3] {
    [p[0] + k * d[0], p[1] + k * d[1], p[2] + k * d[2]]
}

impl Skill for DrawerPullSkill {
    fn next(&mut self, env: &mut dyn Env, obs: &Observation, j: &mut Jitter) -> Result<Option<Waypoint>> {
        let ee = obs.ee_pos;
        let (h, dir, rot) = self.handle(env)?;
        self.rot = rot;
        let grip = along(h, dir, -PAD_BEHIND_GRIP);
        let w = match self.stage {
            DrawerStage::Orient => {
                // Turn the hand where it is (raised to the handle's height band if below it), so
                // the fingers do not sweep through the scene while rotating.
                self.stage = DrawerStage::Pregrasp;
                let z = ee[2].max(h[2] + 0.05);
                Waypoint::to("orient", [ee[0], ee[1], z], rot, OPEN)
                    .speed(0.4)
                    .rot_speed(0.8 * self.speed)
                    .tol(0.03, 0.08)
                    .steps(0, 60)
                    .integral()
            }
            DrawerStage::Pregrasp => {
                self.stage = DrawerStage::Insert;
                let p = along(grip, dir, self.standoff);
                Waypoint::to("pregrasp", p, rot, OPEN).speed(self.speed).tol(0.01, 0.05).wobble(0.03).integral()
            }
            DrawerStage::Insert => {
                self.stage = DrawerStage::Close;
                let site = env.object_pose(&self.p.drawer_site)?.pos;
                let follow = [grip[0] - site[0], grip[1] - site[1], grip[2] - site[2]];
                Waypoint::to("insert", grip, rot, OPEN)
                    .follow(&self.p.drawer_site, follow)
                    .speed(0.4)
                    .tol(0.004, 0.05)
                    .steps(0, 60)
                    .integral()
            }
            DrawerStage::Close => {
                self.stage = DrawerStage::Pull;
                Waypoint::hold("close", ee, rot, CLOSE, j.count(12, 16))
            }
            DrawerStage::Pull => {
                self.stage = DrawerStage::Open;
                self.start = env.object_pose(&self.p.drawer_site)?.pos;
                self.pull_dir = dir;
                let axis = if dir[0].abs() > dir[1].abs() { 0 } else { 1 };
                let goal = along(self.start, dir, self.travel)[axis];
                let above = dir[axis] > 0.0;
                // Aim past the travel: the phase ends when the drawer site has moved far enough.
                let target = along(ee, dir, self.travel + 0.05);
                Waypoint::to("pull", target, rot, CLOSE)
                    .until(&self.p.drawer_site, axis, goal, above)
                    .speed(self.pull_speed)
                    .tol(0.0, f64::INFINITY)
                    .steps(0, 120)
            }
            DrawerStage::Open => {
                let site = env.object_pose(&self.p.drawer_site)?.pos;
                tracing::debug!(opened = self.opened(site), "drawer pulled");
                self.stage = DrawerStage::BackOff;
                Waypoint::hold("open", ee, rot, OPEN, j.count(8, 12))
            }
            DrawerStage::BackOff => {
                self.stage = DrawerStage::Rise;
                Waypoint::to("back-off", along(ee, dir, self.p.back_off), rot, OPEN)
                    .speed(0.5 * self.speed)
                    .tol(0.015, 0.1)
                    .steps(0, 40)
            }
            DrawerStage::Rise => {
                self.stage = DrawerStage::Done;
                if self.p.rise <= 0.0 {
                    return self.next(env, obs, j);
                }
                Waypoint::to("rise", [ee[0], ee[1], ee[2] + self.p.rise], rot, OPEN)
                    .speed(0.6 * self.speed)
                    .tol(0.02, 0.2)
                    .steps(0, 40)
            }
            DrawerStage::Done => return Ok(None),
        };
        Ok(Some(w))
    }
}

/// Parameters of turning a knob with a top-down pinch.
#[derive(Debug, Clone)]
pub struct KnobTurn {
    /// The fixture whose origin the knob sits at.
    pub fixture: String,
    /// The grip point relative to the fixture's origin, in its frame (the ridge's middle, with
    /// the pads at mid-ridge height).
    pub grasp_offset: [f64; 3],
    /// How far to turn the wrist (radians, counter-clockwise from above).
    pub turn: f64,
}

impl KnobTurn {
    pub fn new(fixture: &str) -> Self {
        Self { fixture: fixture.to_string(), grasp_offset: [-0.011, -0.003, 0.035], turn: 1.0 }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum KnobStage {
    Approach,
    Descend,
    Close,
    Turn,
    Open,
    Rise,
    Done,
}

/// The running state of one knob turn.
pub struct KnobTurnSkill {
    p: KnobTurn,
    stage: KnobStage,
    offset: [f64; 3],
    turn: f64,
    speed: f64,
    rot: UnitQuaternion<f64>,
}

impl KnobTurnSkill {
    pub fn new(p: KnobTurn, j: &mut Jitter) -> Self {
        Self {
            stage: KnobStage::Approach,
            offset: add(p.grasp_offset, [j.sym(0.003), j.sym(0.002), j.sym(0.002)]),
            turn: p.turn + j.range(0.0, 0.2),
            speed: j.speed(1.0, 0.3),
            rot: top_down(),
            p,
        }
    }
}

impl Skill for KnobTurnSkill {
    fn next(&mut self, env: &mut dyn Env, obs: &Observation, j: &mut Jitter) -> Result<Option<Waypoint>> {
        let ee = obs.ee_pos;
        let pose = env.object_pose(&self.p.fixture)?;
        let fr = quat_from_wxyz(pose.quat_wxyz);
        let o = fr * Vector3::from(self.offset);
        let g = [pose.pos[0] + o.x, pose.pos[1] + o.y, pose.pos[2] + o.z];
        let w = match self.stage {
            KnobStage::Approach => {
                self.stage = KnobStage::Descend;
                // The ridge runs along the fixture's x: fingers closing across it (along its y).
                self.rot = grasp_orientation(yaw_of(&fr) + j.sym(0.03), 0.0);
                let z = g[2] + 0.10 + j.range(0.0, 0.03);
                Waypoint::to("approach", [g[0], g[1], z], self.rot, OPEN)
                    .speed(self.speed)
                    .tol(0.01, 0.05)
                    .wobble(0.05)
                    .integral()
            }
            KnobStage::Descend => {
                self.stage = KnobStage::Close;
                Waypoint::to("descend", g, self.rot, OPEN).speed(0.5 * self.speed).tol(0.004, 0.05).steps(0, 60)
            }
            KnobStage::Close => {
                self.stage = KnobStage::Turn;
                Waypoint::hold("close", ee, self.rot, CLOSE, j.count(10, 14))
            }
            KnobStage::Turn => {
                self.stage = KnobStage::Open;
                let r = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), self.turn) * self.rot;
                self.rot = r;
                Waypoint::to("turn", ee, r, CLOSE).speed(0.5).rot_speed(0.5).tol(0.01, 0.05).steps(0, 60)
            }
            KnobStage::Open => {
                self.stage = KnobStage::Rise;
                Waypoint::hold("open", ee, self.rot, OPEN, j.count(8, 12))
            }
            KnobStage::Rise => {
                self.stage = KnobStage::Done;
                Waypoint::to("rise", [ee[0], ee[1], ee[2] + 0.08], self.rot, OPEN)
                    .speed(0.6 * self.speed)
                    .tol(0.015, 0.2)
                    .steps(0, 30)
            }
            KnobStage::Done => return Ok(None),
        };
        Ok(Some(w))
    }
}

/// Skills one after the other (e.g. move an object out of the way, open a drawer, then put the
/// object in it).
pub struct Chain {
    skills: Vec<Box<dyn Skill>>,
    at: usize,
}

impl Chain {
    pub fn new(skills: Vec<Box<dyn Skill>>) -> Self {
        Self { skills, at: 0 }
    }
}

impl Skill for Chain {
    fn next(&mut self, env: &mut dyn Env, obs: &Observation, j: &mut Jitter) -> Result<Option<Waypoint>> {
        while let Some(s) = self.skills.get_mut(self.at) {
            if let Some(w) = s.next(env, obs, j)? {
                return Ok(Some(w));
            }
            self.at += 1;
        }
        Ok(None)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn horizontal_pinch_points_the_tool_at_minus_y_with_fingers_along_z() {
        let rot = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), -FRAC_PI_2) * top_down();
        let tool = rot * Vector3::z();
        let fingers = rot * Vector3::y();
        assert!((tool.y + 1.0).abs() < 1e-9 && tool.x.abs() < 1e-9 && tool.z.abs() < 1e-9, "{tool:?}");
        assert!((fingers.z.abs() - 1.0).abs() < 1e-9, "{fingers:?}");
    }

    #[test]
    fn along_moves_by_a_multiple_of_the_direction() {
        assert_eq!(along([1.0, 2.0, 3.0], [0.0, 1.0, 0.0], 0.5), [1.0, 2.5, 3.0]);
    }
}
