//! The waypoint state machine shared by all scripted experts.
//!
//! A skill ([`Skill`]) hands out one [`Waypoint`] at a time, computed from live object poses when
//! the phase begins; [`Scripted`] servos the end effector to it (optionally re-targeting every
//! step onto a moving object) and asks for the next one when it is reached, when an object
//! condition holds, or when the phase runs out of steps. Skills keep their own stage, so they can
//! branch (e.g. re-grasp after a failed lift).
use super::controller::{
    add, compose, dist, quat_from_xyzw, rotation_action, rotation_error, translation_action, translation_action_split,
};
use super::noise::Jitter;
use super::Expert;
use crate::env::Env;
use crate::error::Result;
use crate::obs::Observation;
use nalgebra::{UnitQuaternion, Vector3};
use std::collections::VecDeque;

/// `v` scaled down to norm at most `max`.
fn cap(v: Vector3<f64>, max: f64) -> Vector3<f64> {
    let n = v.norm();
    if n > max {
        v * (max / n)
    } else {
        v
    }
}

/// Re-target every step: the end-effector goal is `gain ⊙ object position + offset` (per axis;
/// gain 1 tracks the object, 0 fixes the coordinate, −1 mirrors it to steer against a drift).
#[derive(Debug, Clone)]
pub struct Follow {
    pub object: String,
    pub gain: [f64; 3],
    pub offset: [f64; 3],
}

impl Follow {
    pub fn target(&self, object: [f64; 3]) -> [f64; 3] {
        [0, 1, 2].map(|i| self.gain[i] * object[i] + self.offset[i])
    }
}

/// End the phase early once `object`'s coordinate `axis` is past `value` (above it when `above`).
#[derive(Debug, Clone)]
pub struct Until {
    pub object: String,
    pub axis: usize,
    pub value: f64,
    pub above: bool,
}

/// One phase of a scripted motion.
#[derive(Debug, Clone)]
pub struct Waypoint {
    pub name: &'static str,
    pub pos: [f64; 3],
    pub rot: UnitQuaternion<f64>,
    pub gripper: f32,
    /// Largest translation action norm (≤ 1, i.e. ≤ 5 cm per step).
    pub speed: f64,
    /// Largest rotation action norm (≤ 1, i.e. ≤ 0.5 rad per step).
    pub rot_speed: f64,
    pub pos_tol: f64,
    pub rot_tol: f64,
    /// The phase lasts at least this many steps (gripper closing, settling).
    pub min_steps: usize,
    /// ... and at most this many, reached or not.
    pub max_steps: usize,
    pub follow: Option<Follow>,
    pub until: Option<Until>,
    /// Per-step uniform noise on the translation action (action units), for free-space moves.
    pub wobble: f64,
    /// Integral action against the steady-state error the OSC leaves under load (a held object,
    /// an extended arm). Only for free-space moves: against a contact it would push harder.
    pub integral: bool,
    /// Servo the height independently of the horizontal motion (see
    /// [`super::controller::translation_action_split`]); for moves along a surface.
    pub hold_height: bool,
    /// End the phase when the hand has stopped moving (blocked by a contact or at the edge of
    /// its reach) instead of waiting for `max_steps`.
    pub stall: bool,
}

impl Waypoint {
    /// A move to `pos` / `rot` with default speed and tolerances (1 cm, 0.05 rad, ≤ 150 steps).
    pub fn to(name: &'static str, pos: [f64; 3], rot: UnitQuaternion<f64>, gripper: f32) -> Self {
        Self {
            name,
            pos,
            rot,
            gripper,
            speed: 1.0,
            rot_speed: 1.0,
            pos_tol: 0.01,
            rot_tol: 0.05,
            min_steps: 0,
            max_steps: 150,
            follow: None,
            until: None,
            wobble: 0.0,
            integral: false,
            hold_height: false,
            stall: true,
        }
    }

    /// Stay at `pos` / `rot` for exactly `steps` steps (e.g. while the gripper closes).
    pub fn hold(name: &'static str, pos: [f64; 3], rot: UnitQuaternion<f64>, gripper: f32, steps: usize) -> Self {
        let mut w = Self::to(name, pos, rot, gripper);
        w.pos_tol = f64::INFINITY;
        w.rot_tol = f64::INFINITY;
        w.min_steps = steps;
        w.max_steps = steps;
        w
    }

    pub fn speed(mut self, s: f64) -> Self {
        self.speed = s;
        self
    }
    pub fn rot_speed(mut self, s: f64) -> Self {
        self.rot_speed = s;
        self
    }
    pub fn tol(mut self, pos: f64, rot: f64) -> Self {
        self.pos_tol = pos;
        self.rot_tol = rot;
        self
    }
    pub fn steps(mut self, min: usize, max: usize) -> Self {
        self.min_steps = min;
        self.max_steps = max.max(min);
        self
    }
    /// Track `object`: goal = its position + `offset`, every step.
    pub fn follow(self, object: &str, offset: [f64; 3]) -> Self {
        self.follow_affine(object, [1.0; 3], offset)
    }
    /// Goal = `gain ⊙ object position + offset`, every step.
    pub fn follow_affine(mut self, object: &str, gain: [f64; 3], offset: [f64; 3]) -> Self {
        self.follow = Some(Follow { object: object.to_string(), gain, offset });
        self
    }
    pub fn until(mut self, object: &str, axis: usize, value: f64, above: bool) -> Self {
        self.until = Some(Until { object: object.to_string(), axis, value, above });
        self
    }
    pub fn wobble(mut self, w: f64) -> Self {
        self.wobble = w;
        self
    }
    pub fn integral(mut self) -> Self {
        self.integral = true;
        self
    }
    pub fn hold_height(mut self) -> Self {
        self.hold_height = true;
        self
    }
    pub fn no_stall(mut self) -> Self {
        self.stall = false;
        self
    }
}

/// A task script: hands out the next waypoint from live state, or `None` when it is done.
pub trait Skill: Send {
    fn next(&mut self, env: &mut dyn Env, obs: &Observation, jitter: &mut Jitter) -> Result<Option<Waypoint>>;
}

impl Skill for Box<dyn Skill> {
    fn next(&mut self, env: &mut dyn Env, obs: &Observation, jitter: &mut Jitter) -> Result<Option<Waypoint>> {
        (**self).next(env, obs, jitter)
    }
}

/// Most phase switches one `act` call may make (a guard against scripts of zero-length phases).
const MAX_SWITCHES: usize = 16;
/// Stall test: over this many steps the hand moved less than `STALL_POS` and turned less than
/// `STALL_ROT`.
const STALL_WINDOW: usize = 8;
const STALL_POS: f64 = 0.002;
const STALL_ROT: f64 = 0.01;
/// Integral action: gain per step, the error band it accumulates in, and its largest contribution.
const KI: f64 = 0.15;
const I_BAND_POS: f64 = 0.03;
const I_MAX_POS: f64 = 0.03;
const I_BAND_ROT: f64 = 0.3;
const I_MAX_ROT: f64 = 0.25;

/// An [`Expert`] driving a [`Skill`]'s waypoints with the pose servo.
pub struct Scripted<S: Skill> {
    skill: S,
    jitter: Jitter,
    current: Option<Waypoint>,
    in_phase: usize,
    step: usize,
    finished: bool,
    grasp_started: Option<usize>,
    last_gripper: f32,
    log: Vec<(&'static str, usize)>,
    /// Recent end-effector poses of this phase (for the stall test).
    recent: VecDeque<([f64; 3], UnitQuaternion<f64>)>,
    i_pos: Vector3<f64>,
    i_rot: Vector3<f64>,
}

impl<S: Skill> Scripted<S> {
    /// Runs `skill`, drawing per-step noise from `jitter` (the stream the skill was built from).
    pub fn new(skill: S, jitter: Jitter) -> Self {
        Self {
            skill,
            jitter,
            current: None,
            in_phase: 0,
            step: 0,
            finished: false,
            grasp_started: None,
            last_gripper: -1.0,
            log: Vec::new(),
            recent: VecDeque::new(),
            i_pos: Vector3::zeros(),
            i_rot: Vector3::zeros(),
        }
    }

    fn stalled(&self) -> bool {
        if self.recent.len() < STALL_WINDOW {
            return false;
        }
        let (Some(old), Some(new)) = (self.recent.front(), self.recent.back()) else { return false };
        dist(old.0, new.0) < STALL_POS && rotation_error(&old.1, &new.1).norm() < STALL_ROT
    }

    fn phase_done(&self, w: &Waypoint, obs: &Observation, env: &mut dyn Env) -> Result<bool> {
        if self.in_phase >= w.max_steps {
            tracing::debug!(phase = w.name, step = self.step, "phase ran out of steps");
            return Ok(true);
        }
        if self.in_phase < w.min_steps {
            return Ok(false);
        }
        if let Some(u) = &w.until {
            let p = env.object_pose(&u.object)?.pos[u.axis];
            if (u.above && p >= u.value) || (!u.above && p <= u.value) {
                return Ok(true);
            }
        }
        if w.stall && self.stalled() {
            tracing::debug!(
                phase = w.name,
                step = self.step,
                err = dist(obs.ee_pos, w.pos),
                "hand stalled; next phase"
            );
            return Ok(true);
        }
        let rot_err = rotation_error(&quat_from_xyzw(obs.ee_quat), &w.rot).norm();
        Ok(dist(obs.ee_pos, w.pos) <= w.pos_tol && rot_err <= w.rot_tol)
    }

    /// Asks the skill for its next phase and starts it (fresh stall window and integral terms);
    /// false when the skill has none left.
    fn start_next_phase(&mut self, env: &mut dyn Env, obs: &Observation) -> Result<bool> {
        match self.skill.next(env, obs, &mut self.jitter)? {
            Some(w) => {
                self.log.push((w.name, self.step));
                self.current = Some(w);
                self.in_phase = 0;
                self.recent.clear();
                self.i_pos = Vector3::zeros();
                self.i_rot = Vector3::zeros();
            }
            None => {
                self.finished = true;
                return Ok(false);
            }
        }
        Ok(true)
    }

    /// The action that servos towards `w` from the hand's pose (`ee_rot`): the goal, with the
    /// integral terms when `w.integral`, through the pose controller, with `w.wobble`.
    fn servo(&mut self, w: &Waypoint, obs: &Observation, ee_rot: &UnitQuaternion<f64>) -> [f32; 7] {
        let (mut goal, mut goal_rot) = (w.pos, w.rot);
        if w.integral {
            let e = Vector3::new(w.pos[0] - obs.ee_pos[0], w.pos[1] - obs.ee_pos[1], w.pos[2] - obs.ee_pos[2]);
            if e.norm() < I_BAND_POS {
                self.i_pos = cap(self.i_pos + e * KI, I_MAX_POS);
            }
            let er = rotation_error(ee_rot, &w.rot);
            if er.norm() < I_BAND_ROT {
                self.i_rot = cap(self.i_rot + er * KI, I_MAX_ROT);
            }
            goal = add(goal, [self.i_pos.x, self.i_pos.y, self.i_pos.z]);
            goal_rot = UnitQuaternion::from_scaled_axis(self.i_rot) * goal_rot;
        }
        let mut t = if w.hold_height {
            translation_action_split(obs.ee_pos, goal, w.speed)
        } else {
            translation_action(obs.ee_pos, goal, w.speed)
        };
        if w.wobble > 0.0 {
            for v in &mut t {
                *v += self.jitter.sym(w.wobble);
            }
        }
        let r = rotation_action(ee_rot, &goal_rot, w.rot_speed);
        tracing::trace!(
            step = self.step,
            phase = w.name,
            ee = ?obs.ee_pos,
            fingers = ?obs.gripper_qpos,
            joints = ?obs.joint_pos,
            target = ?w.pos,
            pos_err = dist(obs.ee_pos, w.pos),
            rot_err = rotation_error(ee_rot, &w.rot).norm(),
            "servo"
        );
        compose(t, r, w.gripper)
    }
}

impl<S: Skill> Expert for Scripted<S> {
    fn act(&mut self, env: &mut dyn Env, obs: &Observation) -> Result<[f32; 7]> {
        for _ in 0..MAX_SWITCHES {
            if self.finished {
                break;
            }
            if self.current.is_none() && !self.start_next_phase(env, obs)? {
                break;
            }
            let Some(mut w) = self.current.take() else { continue };
            if let Some(f) = &w.follow {
                w.pos = f.target(env.object_pose(&f.object)?.pos);
            }
            let ee_rot = quat_from_xyzw(obs.ee_quat);
            self.recent.push_back((obs.ee_pos, ee_rot));
            while self.recent.len() > STALL_WINDOW {
                self.recent.pop_front();
            }
            if self.phase_done(&w, obs, env)? {
                continue; // `current` stays None: the next loop turn asks for the next phase
            }
            let a = self.servo(&w, obs, &ee_rot);
            if w.gripper > 0.0 && self.grasp_started.is_none() {
                self.grasp_started = Some(self.step);
            }
            self.last_gripper = w.gripper;
            self.current = Some(w);
            self.in_phase += 1;
            self.step += 1;
            return Ok(a);
        }
        if !self.finished {
            tracing::warn!(step = self.step, "expert switched phases {MAX_SWITCHES} times in one step; stopping");
            self.finished = true;
        }
        Ok([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, self.last_gripper])
    }

    fn finished(&self) -> bool {
        self.finished
    }

    fn phase(&self) -> &str {
        if self.finished {
            return "done";
        }
        self.current.as_ref().map(|w| w.name).or_else(|| self.log.last().map(|l| l.0)).unwrap_or("start")
    }

    fn grasp_started(&self) -> Option<usize> {
        self.grasp_started
    }

    fn phase_log(&self) -> &[(&'static str, usize)] {
        &self.log
    }
}
