//! One 20 Hz control step with the inner loop in Rust: for each of robosuite's 25 substeps,
//! `mj_forward`, the OSC_POSE controller's update (a second `mj_forward`, Jacobian, mass matrix)
//! and torques, the gripper command, `mj_step`, and the observable clocks, in robosuite's order
//! and on robosuite's own mjModel / mjData. Python is called three times per step
//! (`Bridge.rust_begin`, `rust_sample` at the substep where robosuite samples its observables,
//! `rust_end`), so its side of the simulation (controller goal, gripper state, robot buffers,
//! clocks, time, reward, goal check, observation) is what `env.step` would have left.
//!
//! robosuite computes each substep's dynamics three times: `sim.forward()`, the controller's
//! `mj_forward`, and the one inside `mj_step`. Between them only the controls change (and the
//! constraint solver's warm start, which each solve leaves for the next), so the position and
//! velocity stages (kinematics, collisions, mass matrix, bias forces) come out the same each time
//! and are computed once; the later two start at the acceleration stage (`mj_forwardSkip` from
//! `mjSTAGE_VEL`), on the same inputs, warm start included. `sim_loop_equivalence` holds the
//! result to robosuite's own loop.
use super::clock::Clock;
use super::mujoco::{self, Mujoco, Sim};
use super::osc::{self, ArmState, Jac3, JointMat, JointVec, OscGains};
use nalgebra::{Matrix3, Vector3, Vector6};
use numpy::{PyArray1, PyReadonlyArray1};
use pyo3::exceptions::PyRuntimeError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple};
use std::path::Path;

/// `mjtIntegrator::mjINT_EULER`.
const MJ_INT_EULER: i32 = 0;
/// `mjtEnableBit::mjENBL_FWDINV`.
const MJ_ENBL_FWDINV: i32 = 1 << 2;
/// `mjMAXVAL`: `mj_checkPos` / `mj_checkVel` reset the simulation past it.
const MJ_MAXVAL: f64 = 1e10;

/// What stays fixed for one robosuite sim (`Bridge._rust_static_config`).
#[derive(Clone)]
pub struct Static {
    sim: Sim,
    ptr: Pointers,
    nv: usize,
    substeps: usize,
    dt: f64,
    site: i32,
    qpos_index: [usize; 7],
    qvel_index: [usize; 7],
    joint_pos_index: [usize; 7],
    arm_actuators: [usize; 7],
    torque_low: JointVec,
    torque_high: JointVec,
    grip_actuators: [usize; 2],
    grip_ranges: [[f64; 2]; 2],
    grip_speed: f64,
    force_adr: usize,
    torque_adr: usize,
    /// The model integrates with Euler and does not compare forward and inverse dynamics, so
    /// `mj_step` is `mj_checkPos`, `mj_checkVel`, `mj_forward`, `mj_checkAcc`, `mj_Euler`.
    euler: bool,
    gains: OscGains,
    lib: &'static Mujoco,
}

/// Raw views into mjData's arrays, with their lengths.
#[derive(Clone, Copy)]
struct Pointers {
    qpos: (*mut f64, usize),
    qvel: (*mut f64, usize),
    ctrl: (*mut f64, usize),
    qfrc_bias: (*mut f64, usize),
    site_xpos: (*mut f64, usize),
    site_xmat: (*mut f64, usize),
    qm: (*mut f64, usize),
    sensordata: (*mut f64, usize),
}

// SAFETY: the pointers are only dereferenced while the GIL is held and the bridge keeps the sim.
unsafe impl Send for Static {}

/// The Rust loop's cache of the static config, per bridge object, and where its steps' time went.
#[derive(Default)]
pub struct Cache {
    generation: i64,
    config: Option<Static>,
    pub timings: Timings,
}

/// Wall time of the Rust loop's steps by part, summed over `steps`.
#[derive(Debug, Clone, Copy, Default)]
pub struct Timings {
    pub steps: u64,
    /// `Bridge.rust_begin` and reading its answer.
    pub begin: std::time::Duration,
    /// The substeps: controller, libmujoco's stages and integration, without the observables.
    pub substeps: std::time::Duration,
    /// `Bridge.rust_sample`: the observables robosuite samples (and the cameras, when drawn).
    pub sample: std::time::Duration,
    /// `Bridge.rust_end`: state written back, reward, goal check, observation.
    pub end: std::time::Duration,
}

fn err(msg: impl Into<String>) -> PyErr {
    PyRuntimeError::new_err(msg.into())
}

fn read<T: for<'a, 'py> FromPyObject<'a, 'py>>(d: &Bound<'_, PyDict>, key: &str) -> PyResult<T> {
    d.get_item(key)?
        .ok_or_else(|| err(format!("the bridge's Rust-loop config has no {key}")))?
        .extract::<T>()
        .map_err(|e| err(format!("the bridge's Rust-loop config: {key}: {}", Into::<PyErr>::into(e))))
}

fn arr<const N: usize, T: Copy>(v: Vec<T>, what: &str) -> PyResult<[T; N]> {
    let n = v.len();
    v.try_into().map_err(|_| err(format!("{what}: expected {N} values, got {n}")))
}

fn vec6(v: Vec<f64>, what: &str) -> PyResult<Vector6<f64>> {
    Ok(Vector6::from(arr::<6, f64>(v, what)?))
}

fn parse_static(d: &Bound<'_, PyDict>) -> PyResult<Static> {
    let lib_path: String = read(d, "lib")?;
    let lib = mujoco::load(Path::new(&lib_path)).map_err(|e| err(e.to_string()))?;
    let p = |k: &str| -> PyResult<*mut f64> { Ok(read::<usize>(d, k)? as *mut f64) };
    let (nq, nv, nu, nsite, nm, ns): (usize, usize, usize, usize, usize, usize) =
        (read(d, "nq")?, read(d, "nv")?, read(d, "nu")?, read(d, "nsite")?, read(d, "nM")?, read(d, "nsensordata")?);
    let ptr = Pointers {
        qpos: (p("qpos")?, nq),
        qvel: (p("qvel")?, nv),
        ctrl: (p("ctrl")?, nu),
        qfrc_bias: (p("qfrc_bias")?, nv),
        site_xpos: (p("site_xpos")?, nsite * 3),
        site_xmat: (p("site_xmat")?, nsite * 9),
        qm: (p("qM")?, nm),
        sensordata: (p("sensordata")?, ns),
    };
    let idx = |k: &str| -> PyResult<[usize; 7]> { arr(read::<Vec<usize>>(d, k)?, k) };
    let s = Static {
        sim: Sim { model: read::<usize>(d, "model")? as *const _, data: read::<usize>(d, "data")? as *mut _ },
        ptr,
        nv,
        substeps: read(d, "substeps")?,
        dt: read(d, "dt")?,
        site: read(d, "site")?,
        qpos_index: idx("qpos_index")?,
        qvel_index: idx("qvel_index")?,
        joint_pos_index: idx("joint_pos_index")?,
        arm_actuators: idx("arm_actuators")?,
        torque_low: JointVec::from(arr::<7, f64>(read(d, "torque_low")?, "torque_low")?),
        torque_high: JointVec::from(arr::<7, f64>(read(d, "torque_high")?, "torque_high")?),
        grip_actuators: arr(read(d, "grip_actuators")?, "grip_actuators")?,
        grip_ranges: {
            let r: Vec<Vec<f64>> = read(d, "grip_ranges")?;
            let one = |v: &Vec<f64>| -> PyResult<[f64; 2]> { arr(v.clone(), "grip_ranges") };
            arr([one(&r[0])?, one(&r[1])?].to_vec(), "grip_ranges")?
        },
        grip_speed: read(d, "grip_speed")?,
        force_adr: read(d, "force_adr")?,
        torque_adr: read(d, "torque_adr")?,
        euler: read::<i32>(d, "integrator")? == MJ_INT_EULER && read::<i32>(d, "enableflags")? & MJ_ENBL_FWDINV == 0,
        gains: OscGains {
            kp: vec6(read(d, "kp")?, "kp")?,
            kd: vec6(read(d, "kd")?, "kd")?,
            input_min: vec6(read(d, "input_min")?, "input_min")?,
            input_max: vec6(read(d, "input_max")?, "input_max")?,
            output_min: vec6(read(d, "output_min")?, "output_min")?,
            output_max: vec6(read(d, "output_max")?, "output_max")?,
        },
        lib,
    };
    let in_range = |ix: &[usize], n: usize| ix.iter().all(|&i| i < n);
    let ok = in_range(&s.qpos_index, nq)
        && in_range(&s.joint_pos_index, nq)
        && in_range(&s.qvel_index, nv)
        && in_range(&s.arm_actuators, nu)
        && in_range(&s.grip_actuators, nu)
        && (s.site as usize) < nsite
        && s.force_adr + 3 <= ns
        && s.torque_adr + 3 <= ns
        && nm > 0
        && s.substeps > 0;
    if !ok || s.sim.model.is_null() || s.sim.data.is_null() {
        return Err(err("the bridge's Rust-loop config has indices outside the model"));
    }
    Ok(s)
}

impl Static {
    fn slice(&self, p: (*mut f64, usize)) -> &[f64] {
        // SAFETY: a live mjData array of that length (see `Pointers`); read while the GIL is held
        // and no Python code runs.
        unsafe { std::slice::from_raw_parts(p.0, p.1) }
    }
    #[allow(clippy::mut_from_ref)]
    fn slice_mut(&self, p: (*mut f64, usize)) -> &mut [f64] {
        // SAFETY: as `slice`; the only live view of that array while it is written.
        unsafe { std::slice::from_raw_parts_mut(p.0, p.1) }
    }

    /// No qpos or qvel value that `mj_checkPos` / `mj_checkVel` would call bad (`mju_isBad`).
    fn finite_state(&self) -> bool {
        let ok = |v: &f64| !v.is_nan() && v.abs() <= MJ_MAXVAL;
        self.slice(self.ptr.qpos).iter().all(ok) && self.slice(self.ptr.qvel).iter().all(ok)
    }

    /// `Controller.update`'s reads after its `mj_forward`.
    fn read_arm(&self, jacp: &mut [f64], jacr: &mut [f64], full: &mut [f64]) -> ArmState {
        let (nv, sid) = (self.nv, self.site as usize);
        // SAFETY: the sim is live (see `Pointers`); buffers are 3 * nv and nv * nv long.
        unsafe {
            self.lib.jac_site(self.sim, jacp, jacr, self.site);
            self.lib.full_m(self.sim, full, self.ptr.qm.0);
        }
        let (qpos, qvel) = (self.slice(self.ptr.qpos), self.slice(self.ptr.qvel));
        let xpos = &self.slice(self.ptr.site_xpos)[3 * sid..3 * sid + 3];
        let xmat = &self.slice(self.ptr.site_xmat)[9 * sid..9 * sid + 9];
        let dot = |row: &[f64]| row.iter().zip(qvel).fold(0.0, |a, (j, v)| a + j * v);
        let vel = |jac: &[f64]| Vector3::new(dot(&jac[..nv]), dot(&jac[nv..2 * nv]), dot(&jac[2 * nv..]));
        let cols = |jac: &[f64]| Jac3::from_fn(|r, c| jac[r * nv + self.qvel_index[c]]);
        ArmState {
            ee_pos: Vector3::new(xpos[0], xpos[1], xpos[2]),
            ee_ori: Matrix3::from_row_slice(xmat),
            ee_pos_vel: vel(jacp),
            ee_ori_vel: vel(jacr),
            joint_pos: JointVec::from_fn(|i, _| qpos[self.qpos_index[i]]),
            joint_vel: JointVec::from_fn(|i, _| qvel[self.qvel_index[i]]),
            j_pos: cols(jacp),
            j_ori: cols(jacr),
            mass: JointMat::from_fn(|r, c| full[self.qvel_index[r] * nv + self.qvel_index[c]]),
            bias: JointVec::zeros(),
        }
    }
}

fn np<'py>(py: Python<'py>, v: &[f64]) -> Bound<'py, PyArray1<f64>> {
    PyArray1::from_slice(py, v)
}

fn stale_arm(t: &Bound<'_, PyTuple>) -> PyResult<ArmState> {
    let v = |i: usize| -> PyResult<Vec<f64>> {
        let a: PyReadonlyArray1<f64> = t.get_item(i)?.extract()?;
        Ok(a.as_slice()?.to_vec())
    };
    let v3 = |i: usize| -> PyResult<Vector3<f64>> { Ok(Vector3::from(arr::<3, f64>(v(i)?, "controller state")?)) };
    let v7 = |i: usize| -> PyResult<JointVec> { Ok(JointVec::from(arr::<7, f64>(v(i)?, "controller state")?)) };
    let m = |i: usize, n: usize| -> PyResult<Vec<f64>> {
        let x = v(i)?;
        if x.len() != n {
            return Err(err(format!("controller state: expected {n} values, got {}", x.len())));
        }
        Ok(x)
    };
    Ok(ArmState {
        ee_pos: v3(0)?,
        ee_ori: Matrix3::from_row_slice(&m(1, 9)?),
        ee_pos_vel: v3(2)?,
        ee_ori_vel: v3(3)?,
        joint_pos: v7(4)?,
        joint_vel: v7(5)?,
        j_pos: Jac3::from_row_slice(&m(6, 21)?),
        j_ori: Jac3::from_row_slice(&m(7, 21)?),
        mass: JointMat::from_row_slice(&m(8, 49)?),
        bias: JointVec::zeros(),
    })
}

fn row_major<const R: usize, const C: usize>(m: &nalgebra::SMatrix<f64, R, C>) -> Vec<f64> {
    (0..R).flat_map(|r| (0..C).map(move |c| m[(r, c)])).collect()
}

/// What `SingleArm.control` pushes into the robot's buffers at the policy substep: joint
/// positions, clipped torques, eef force and torque, eef position, orientation (row-major), velocity.
type FirstSubstep = (Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>);

/// What `Bridge.rust_begin` hands over for one step: the sim's static config, the controller's
/// goal and reference posture, the gripper's current action, the observables' clocks and, when
/// robosuite's controller state is still fresh from the last substep, that state.
struct Begun {
    s: Static,
    goal_pos: Vector3<f64>,
    goal_ori: Matrix3<f64>,
    initial_joint: JointVec,
    grip: [f64; 2],
    clocks: Vec<Clock>,
    arm: Option<ArmState>,
}

/// What the substeps leave for `Bridge.rust_end`.
struct Substepped {
    goal_pos: Vector3<f64>,
    goal_ori: Matrix3<f64>,
    arm: ArmState,
    torques: JointVec,
    clipped: JointVec,
    grip: [f64; 2],
    first: FirstSubstep,
    clocks: Vec<Clock>,
    /// Time spent in `Bridge.rust_sample` (observables, cameras).
    sampling: std::time::Duration,
}

/// One control step of `bridge` (a `vla_bridge.Bridge`) with `action`, the Rust loop. Returns
/// what `Bridge.step` returns: the packed observation tuple, then reward and done.
pub fn step<'py>(
    bridge: &Bound<'py, PyAny>,
    cache: &mut Cache,
    action: &[f64; 7],
    render: bool,
) -> PyResult<Bound<'py, PyTuple>> {
    let t0 = std::time::Instant::now();
    let b = begin(bridge, cache)?;
    let t_begin = t0.elapsed();
    let t1 = std::time::Instant::now();
    let r = substeps(bridge, b, action, render)?;
    let t_substeps = t1.elapsed().saturating_sub(r.sampling);
    let t2 = std::time::Instant::now();
    let out = end(bridge, action, render, &r)?;
    let t = &mut cache.timings;
    t.steps += 1;
    t.begin += t_begin;
    t.substeps += t_substeps;
    t.sample += r.sampling;
    t.end += t2.elapsed();
    Ok(out)
}

/// `Bridge.rust_begin`: the state the step starts from, and the static config when the sim is new.
fn begin(bridge: &Bound<'_, PyAny>, cache: &mut Cache) -> PyResult<Begun> {
    let begun = bridge.call_method1("rust_begin", (cache.generation,))?;
    let (generation, config, state): (i64, Bound<'_, PyAny>, Bound<'_, PyTuple>) = begun.extract()?;
    if !config.is_none() {
        cache.config = Some(parse_static(config.cast::<PyDict>()?)?);
        cache.generation = generation;
    }
    let s = match (&cache.config, cache.generation == generation) {
        (Some(s), true) => s.clone(),
        _ => return Err(err("the bridge sent no Rust-loop config for its current sim")),
    };
    let get = |i: usize| -> PyResult<Vec<f64>> {
        let a: PyReadonlyArray1<f64> = state.get_item(i)?.extract()?;
        Ok(a.as_slice()?.to_vec())
    };
    let goal_pos = Vector3::from(arr::<3, f64>(get(0)?, "goal_pos")?);
    let goal_ori = Matrix3::from_row_slice(&arr::<9, f64>(get(1)?, "goal_ori")?);
    let initial_joint = JointVec::from(arr::<7, f64>(get(2)?, "initial_joint")?);
    // A fresh gripper holds one value (`np.zeros(dof)`), which robosuite broadcasts over both fingers.
    let grip = match get(3)?.as_slice() {
        [c] => [*c, *c],
        [l, r] => [*l, *r],
        other => return Err(err(format!("gripper current_action: expected 1 or 2 values, got {}", other.len()))),
    };
    let clocks: Vec<(bool, f64, bool, f64, f64)> = state.get_item(4)?.extract()?;
    let clocks: Vec<Clock> = clocks
        .into_iter()
        .map(|(enabled, time, sampled, period, delay)| Clock { enabled, time, sampled, period, delay })
        .collect();
    let stale = state.get_item(5)?;
    let arm = if stale.is_none() { None } else { Some(stale_arm(stale.cast::<PyTuple>()?)?) };
    Ok(Begun { s, goal_pos, goal_ori, initial_joint, grip, clocks, arm })
}

/// The 25 substeps in robosuite's order: `mj_forward`, the OSC update where robosuite makes one
/// (a fresh controller state), torques, gripper, `mj_step`, and the observables whose clocks fire.
fn substeps(bridge: &Bound<'_, PyAny>, b: Begun, action: &[f64; 7], render: bool) -> PyResult<Substepped> {
    let Begun { s, mut goal_pos, mut goal_ori, initial_joint, mut grip, mut clocks, mut arm } = b;
    let mut sampling = std::time::Duration::ZERO;
    let (nv, lib, sim) = (s.nv, s.lib, s.sim);
    let (mut jacp, mut jacr, mut full) = (vec![0.0; 3 * nv], vec![0.0; 3 * nv], vec![0.0; nv * nv]);
    let arm_action = [action[0], action[1], action[2], action[3], action[4], action[5]];
    let mut torques = JointVec::zeros();
    let mut clipped = JointVec::zeros();
    let mut first: Option<FirstSubstep> = None;
    for k in 0..s.substeps {
        // SAFETY: the sim is live (see `Pointers`).
        unsafe { lib.forward(sim) };
        // `Controller.update` (at every substep but a policy substep that finds its state fresh
        // from the last step) runs `mj_forward` again on the same state: only its acceleration
        // stage can differ, through the warm start the first one left.
        if k > 0 || arm.is_none() {
            // SAFETY: as above.
            unsafe { lib.forward_from_velocity(sim) };
            arm = Some(s.read_arm(&mut jacp, &mut jacr, &mut full));
        }
        let a = arm.as_mut().ok_or_else(|| err("no controller state"))?;
        if k == 0 {
            (goal_pos, goal_ori) = osc::set_goal(&s.gains, a, &arm_action, &goal_ori);
        }
        let bias = s.slice(s.ptr.qfrc_bias);
        a.bias = JointVec::from_fn(|i, _| bias[s.qvel_index[i]]);
        torques = osc::torques(&s.gains, a, &goal_pos, &goal_ori, &initial_joint)
            .ok_or_else(|| err("the arm's mass matrix is singular (robosuite's OSC would raise LinAlgError)"))?;
        clipped = osc::clip(&torques, &s.torque_low, &s.torque_high);
        grip = osc::gripper_command(&grip, action[6], s.grip_speed);
        let grip_ctrl = osc::gripper_ctrl(&grip, &s.grip_ranges);
        let ctrl = s.slice_mut(s.ptr.ctrl);
        for (i, &u) in s.grip_actuators.iter().enumerate() {
            ctrl[u] = grip_ctrl[i];
        }
        for (i, &u) in s.arm_actuators.iter().enumerate() {
            ctrl[u] = clipped[i];
        }
        if k == 0 {
            first = Some(first_substep(&s, a, &clipped));
        }
        // SAFETY: the sim is live (see `Pointers`).
        unsafe {
            if s.euler && s.finite_state() {
                lib.step_from_velocity(sim)
            } else {
                lib.step(sim)
            }
        };
        let fire: Vec<usize> = clocks.iter_mut().enumerate().filter_map(|(i, c)| c.tick(s.dt).then_some(i)).collect();
        if !fire.is_empty() {
            let ts = std::time::Instant::now();
            let delays: Vec<f64> = bridge.call_method1("rust_sample", (fire.clone(), render))?.extract()?;
            for (i, d) in fire.into_iter().zip(delays) {
                clocks[i].delay = d;
            }
            sampling += ts.elapsed();
        }
    }
    let arm = arm.ok_or_else(|| err("no controller state"))?;
    let first = first.ok_or_else(|| err("a control step needs at least one substep"))?;
    Ok(Substepped { goal_pos, goal_ori, arm, torques, clipped, grip, first, clocks, sampling })
}

/// What `SingleArm.control` records at the policy substep (see [`FirstSubstep`]).
fn first_substep(s: &Static, a: &ArmState, clipped: &JointVec) -> FirstSubstep {
    let (qpos, sens) = (s.slice(s.ptr.qpos), s.slice(s.ptr.sensordata));
    let ft: Vec<f64> =
        sens[s.force_adr..s.force_adr + 3].iter().chain(&sens[s.torque_adr..s.torque_adr + 3]).copied().collect();
    let vel: Vec<f64> = a.ee_pos_vel.iter().chain(a.ee_ori_vel.iter()).copied().collect();
    (
        s.joint_pos_index.iter().map(|&i| qpos[i]).collect(),
        clipped.as_slice().to_vec(),
        ft,
        a.ee_pos.as_slice().to_vec(),
        row_major(&a.ee_ori),
        vel,
    )
}

/// `Bridge.rust_end`: the controller's, robot's and clocks' state written back to robosuite,
/// which then computes reward, goal check and observation.
fn end<'py>(
    bridge: &Bound<'py, PyAny>,
    action: &[f64; 7],
    render: bool,
    r: &Substepped,
) -> PyResult<Bound<'py, PyTuple>> {
    let py = bridge.py();
    let a = &r.arm;
    let ctl = (
        (np(py, r.goal_pos.as_slice()), np(py, &row_major(&r.goal_ori))),
        (
            np(py, a.ee_pos.as_slice()),
            np(py, &row_major(&a.ee_ori)),
            np(py, a.ee_pos_vel.as_slice()),
            np(py, a.ee_ori_vel.as_slice()),
            np(py, a.joint_pos.as_slice()),
            np(py, a.joint_vel.as_slice()),
            np(py, &row_major(&a.j_pos)),
            np(py, &row_major(&a.j_ori)),
            np(py, &row_major(&a.mass)),
        ),
        (np(py, r.torques.as_slice()), np(py, r.clipped.as_slice()), np(py, &r.grip)),
    );
    let (jp, tau1, ft, eep, eeo, vel) = &r.first;
    let first = (np(py, jp), np(py, tau1), np(py, ft), np(py, eep), np(py, eeo), np(py, vel));
    let clocks: Vec<(f64, bool)> = r.clocks.iter().map(|c| (c.time, c.sampled)).collect();
    let out = bridge.call_method1("rust_end", (np(py, action), render, ctl, first, clocks))?;
    Ok(out.cast_into::<PyTuple>()?)
}
