//! A LIBERO environment driven from Rust. [`Env`] is the interface experts, datagen, evaluation
//! and APA grafting program against; [`LocalEnv`] implements it with the embedded interpreter in
//! this process, and `RemoteEnv` (worker.rs) with a `vla sim-worker` subprocess.
use crate::control;
use crate::error::{Result, SimError};
use crate::obs::{
    validate_action, EnvOptions, Extent, Frames, JointKind, JointSlot, Observation, Pose, Reset, SceneLayout,
    SceneObject, SimLoop, StepOutput, TaskInfo,
};
use crate::python::{ctx, with_bridge};
use numpy::{PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3};
use pyo3::prelude::*;
use pyo3::types::PyTuple;

/// Operations on one LIBERO scene.
pub trait Env: Send {
    fn info(&self) -> &TaskInfo;
    /// Resets (official init state, explicit state, or sampled layout), then runs the settle
    /// steps; the cameras are drawn only with [`Frames::Render`].
    fn reset_with(&mut self, how: &Reset, frames: Frames) -> Result<Observation>;
    /// One 20 Hz control step with a 7-D OSC_POSE delta action in [-1, 1]; the cameras are drawn
    /// only with [`Frames::Render`].
    fn step_with(&mut self, action: &[f32], frames: Frames) -> Result<StepOutput>;
    /// Sets the flattened state `[time, qpos, qvel]` and observes it; the cameras are drawn only
    /// with [`Frames::Render`].
    fn set_state_with(&mut self, state: &[f64], frames: Frames) -> Result<Observation>;
    /// [`Env::reset_with`], every frame drawn.
    fn reset(&mut self, how: &Reset) -> Result<Observation> {
        self.reset_with(how, Frames::Render)
    }
    /// [`Env::step_with`], every frame drawn.
    fn step(&mut self, action: &[f32]) -> Result<StepOutput> {
        self.step_with(action, Frames::Render)
    }
    /// Sets the flattened state and returns the observation there, frames drawn.
    fn set_state(&mut self, state: &[f64]) -> Result<Observation> {
        self.set_state_with(state, Frames::Render)
    }
    fn check_success(&mut self) -> Result<bool>;
    fn object_pose(&mut self, name: &str) -> Result<Pose>;
    /// Half-size of a region site (x, y, z).
    fn region_half_size(&mut self, name: &str) -> Result<[f64; 3]>;
    /// The box around an object's collision geoms at its current pose, relative to its origin.
    fn object_extent(&mut self, name: &str) -> Result<Extent>;
    /// The flattened MuJoCo state `[time, qpos, qvel]`.
    fn get_state(&mut self) -> Result<Vec<f64>>;
    /// The task's official init states (each a flattened MuJoCo state).
    fn init_states(&mut self) -> Result<Vec<Vec<f64>>>;
    /// The current MJCF model as XML (LIBERO datasets store it per demo).
    fn model_xml(&mut self) -> Result<String>;
    /// Joints by name with their state addresses, and the scene's objects and fixtures.
    fn scene_layout(&mut self) -> Result<SceneLayout>;
    /// Model-level poses (relative to the parent body) of named bodies, e.g. fixture root bodies,
    /// which LIBERO samples at every reset and which are not part of the flattened state.
    fn body_poses(&mut self, bodies: &[String]) -> Result<Vec<Pose>>;
    /// Writes model-level body poses, then recomputes the kinematics. A later reset resamples them.
    fn set_body_poses(&mut self, poses: &[(String, Pose)]) -> Result<()>;
}

/// An environment in this process's embedded interpreter.
pub struct LocalEnv {
    obj: Py<PyAny>,
    info: TaskInfo,
    settle: usize,
    sim_loop: SimLoop,
    rust_loop: control::step::Cache,
}

/// LIBERO's settle action (`Bridge.SETTLE_ACTION`): no motion, gripper open.
const SETTLE_ACTION: [f64; 7] = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0];

fn arr<const N: usize>(t: &Bound<'_, PyTuple>, i: usize, what: &str) -> PyResult<[f64; N]> {
    let a: PyReadonlyArray1<f64> = t.get_item(i)?.extract()?;
    let s = a.as_slice()?;
    s.try_into()
        .map_err(|_| pyo3::exceptions::PyValueError::new_err(format!("{what}: expected {N} values, got {}", s.len())))
}

fn image(obj: &Bound<'_, PyAny>) -> PyResult<Vec<u8>> {
    let a: PyReadonlyArray3<u8> = obj.extract()?;
    Ok(a.as_slice()?.to_vec())
}

/// Unpacks the bridge's observation tuple `(img, wrist, pos, quat, axis_angle, gripper, joints)`;
/// `img` is `None` when the frames were skipped.
pub(crate) fn unpack_obs(t: &Bound<'_, PyTuple>, image_size: usize) -> PyResult<Observation> {
    let (a, w) = (t.get_item(0)?, t.get_item(1)?);
    Ok(Observation {
        image_size,
        frames_skipped: a.is_none(),
        agentview: if a.is_none() { Vec::new() } else { image(&a)? },
        wrist: if w.is_none() { None } else { Some(image(&w)?) },
        ee_pos: arr(t, 2, "ee_pos")?,
        ee_quat: arr(t, 3, "ee_quat")?,
        ee_axis_angle: arr(t, 4, "ee_axis_angle")?,
        gripper_qpos: arr(t, 5, "gripper_qpos")?,
        joint_pos: arr(t, 6, "joint_pos")?,
    })
}

impl LocalEnv {
    /// Opens a task by suite and LIBERO task name (the BDDL file's stem).
    pub fn open(suite: &str, task: &str, opts: &EnvOptions) -> Result<Self> {
        if opts.image_size < 8 || opts.image_size > 1024 {
            return Err(SimError::Invalid(format!("image_size {} out of range 8..=1024", opts.image_size)));
        }
        let what = format!("opening {suite}/{task}");
        with_bridge(|py, m| {
            let args = (suite, task, opts.image_size, opts.wrist, opts.fast_render, opts.bddl_override.clone());
            let kwargs = pyo3::types::PyDict::new(py);
            let open = kwargs
                .set_item("lean_render", opts.lean_render)
                .and_then(|_| kwargs.set_item("reference_render", opts.reference_render))
                .and_then(|_| m.getattr("Bridge"))
                .and_then(|c| c.call(args, Some(&kwargs)));
            let obj = ctx(py, open, &what)?;
            let info = ctx(py, read_info(&obj, suite, task, opts), &what)?;
            Ok(Self {
                obj: obj.unbind(),
                info,
                settle: opts.settle_steps,
                sim_loop: opts.sim_loop,
                rust_loop: control::step::Cache::default(),
            })
        })
    }

    fn call<R>(&self, what: &str, f: impl FnOnce(&Bound<'_, PyAny>) -> PyResult<R>) -> Result<R> {
        with_bridge(|py, _| ctx(py, f(self.obj.bind(py)), &format!("{what} ({}/{})", self.info.suite, self.info.name)))
    }

    /// Switches the inner loop of the following steps (the state carries over: a Python step may
    /// follow a Rust one and the other way round).
    pub fn set_sim_loop(&mut self, sim_loop: SimLoop) {
        self.sim_loop = sim_loop;
    }

    pub fn sim_loop(&self) -> SimLoop {
        self.sim_loop
    }

    /// Where the Rust loop's steps spent their time so far.
    pub fn rust_loop_timings(&self) -> control::step::Timings {
        self.rust_loop.timings
    }

    /// The bridge's reset followed by `settle` settle steps in robosuite's own loop.
    fn reset_python(&mut self, how: &Reset, settle: usize, r: bool) -> Result<Observation> {
        match how {
            Reset::Init(i) => {
                let n = self.info.num_init_states;
                if *i >= n {
                    return Err(SimError::Invalid(format!(
                        "init-state index {i} out of range: {}/{} has {n} official init states (0..{})",
                        self.info.suite,
                        self.info.name,
                        n.saturating_sub(1)
                    )));
                }
                self.call_obs("reset to an official init state", |o| o.call_method1("reset_init", (*i, settle, r)))
            }
            Reset::State(s) => {
                if s.iter().any(|v| !v.is_finite()) {
                    return Err(SimError::Invalid("reset state contains NaN or inf".into()));
                }
                let s = s.clone();
                self.call_obs("reset to an explicit state", |o| o.call_method1("reset_state", (s, settle, r)))
            }
            Reset::Sampled(seed) => {
                self.call_obs("reset to a sampled layout", |o| o.call_method1("reset_sampled", (*seed, settle, r)))
            }
            // The bridge refuses a margin outside [0, MAX_LAYOUT_MARGIN_M], naming it.
            Reset::Widened { seed, margin_m } => self.call_obs("reset to a widened sampled layout", |o| {
                o.call_method1("reset_sampled", (*seed, settle, r, *margin_m))
            }),
        }
    }

    /// One control step with the inner loop in Rust ([`control::step`]).
    fn rust_step(&mut self, a: &[f64; 7], render: bool) -> Result<StepOutput> {
        let size = self.info.image_size;
        let what = format!("step, Rust loop ({}/{})", self.info.suite, self.info.name);
        let (obj, cache) = (&self.obj, &mut self.rust_loop);
        with_bridge(|py, _| {
            let mut run = || -> PyResult<StepOutput> {
                let t = control::step::step(obj.bind(py), cache, a, render)?;
                let obs = unpack_obs(&t, size)?;
                Ok(StepOutput { obs, reward: t.get_item(7)?.extract()?, done: t.get_item(8)?.extract()? })
            };
            ctx(py, run(), &what)
        })
    }

    fn call_obs(
        &self,
        what: &str,
        f: impl for<'py> FnOnce(&Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>>,
    ) -> Result<Observation> {
        let size = self.info.image_size;
        self.call(what, |o| {
            let r = f(o)?;
            unpack_obs(r.cast::<PyTuple>()?, size)
        })
    }
}

fn read_info(obj: &Bound<'_, PyAny>, suite: &str, task: &str, opts: &EnvOptions) -> PyResult<TaskInfo> {
    let py = obj.py();
    let s = |name: &str| -> PyResult<String> { obj.getattr(name)?.extract() };
    let (movable_objects, fixtures, regions): (Vec<String>, Vec<String>, Vec<String>) =
        obj.call_method0("object_names")?.extract()?;
    let env_args_json: String = py.import("json")?.call_method1("dumps", (obj.getattr("env_args")?,))?.extract()?;
    Ok(TaskInfo {
        suite: suite.to_string(),
        name: task.to_string(),
        language: s("language")?,
        bddl_language: s("bddl_language")?,
        problem_name: s("problem_name")?,
        bddl_file: s("bddl_file")?,
        bddl_content: s("bddl_content")?,
        env_args_json,
        obj_of_interest: obj.call_method0("obj_of_interest")?.extract()?,
        movable_objects,
        fixtures,
        regions,
        num_init_states: obj.call_method0("num_init_states")?.extract()?,
        image_size: opts.image_size,
        wrist: opts.wrist,
    })
}

impl Env for LocalEnv {
    fn info(&self) -> &TaskInfo {
        &self.info
    }

    fn reset_with(&mut self, how: &Reset, frames: Frames) -> Result<Observation> {
        let r = frames.render();
        // The Rust loop runs the settle steps itself, so the reset asks Python for none.
        let (settle, rust_settle) = match self.sim_loop {
            SimLoop::Python => (self.settle, 0),
            SimLoop::Rust => (0, self.settle),
        };
        let mut obs = self.reset_python(how, settle, r && rust_settle == 0)?;
        for i in 0..rust_settle {
            obs = self.rust_step(&SETTLE_ACTION, r && i + 1 == rust_settle)?.obs;
        }
        Ok(obs)
    }

    fn step_with(&mut self, action: &[f32], frames: Frames) -> Result<StepOutput> {
        let a = validate_action(action)?;
        if self.sim_loop == SimLoop::Rust {
            return self.rust_step(&a, frames.render());
        }
        let size = self.info.image_size;
        self.call("step", |o| {
            let np = o.py().import("numpy")?;
            let arr = np.call_method1("array", (a.to_vec(),))?;
            let r = o.call_method1("step", (arr, frames.render()))?;
            let t = r.cast::<PyTuple>()?;
            let obs = unpack_obs(t, size)?;
            Ok(StepOutput { obs, reward: t.get_item(7)?.extract()?, done: t.get_item(8)?.extract()? })
        })
    }

    fn check_success(&mut self) -> Result<bool> {
        self.call("check_success", |o| o.call_method0("check_success")?.extract())
    }

    fn object_pose(&mut self, name: &str) -> Result<Pose> {
        self.call("object_pose", |o| {
            let (p, q): (PyReadonlyArray1<f64>, PyReadonlyArray1<f64>) =
                o.call_method1("object_pose", (name,))?.extract()?;
            let (p, q) = (p.as_slice()?, q.as_slice()?);
            Ok(Pose { pos: [p[0], p[1], p[2]], quat_wxyz: [q[0], q[1], q[2], q[3]] })
        })
    }

    fn region_half_size(&mut self, name: &str) -> Result<[f64; 3]> {
        self.call("region_half_size", |o| {
            let a: PyReadonlyArray1<f64> = o.call_method1("region_half_size", (name,))?.extract()?;
            let s = a.as_slice()?;
            Ok([s[0], *s.get(1).unwrap_or(&0.0), *s.get(2).unwrap_or(&0.0)])
        })
    }

    fn object_extent(&mut self, name: &str) -> Result<Extent> {
        self.call("object_extent", |o| {
            let (lo, hi): (PyReadonlyArray1<f64>, PyReadonlyArray1<f64>) =
                o.call_method1("object_extent", (name,))?.extract()?;
            let (lo, hi) = (lo.as_slice()?, hi.as_slice()?);
            Ok(Extent { lo: [lo[0], lo[1], lo[2]], hi: [hi[0], hi[1], hi[2]] })
        })
    }

    fn get_state(&mut self) -> Result<Vec<f64>> {
        self.call("get_state", |o| {
            let a: PyReadonlyArray1<f64> = o.call_method0("get_state")?.extract()?;
            Ok(a.as_slice()?.to_vec())
        })
    }

    fn set_state_with(&mut self, state: &[f64], frames: Frames) -> Result<Observation> {
        if state.iter().any(|v| !v.is_finite()) {
            return Err(SimError::Invalid("state contains NaN or inf".into()));
        }
        let s = state.to_vec();
        self.call_obs("set_state", |o| o.call_method1("set_state", (s, frames.render())))
    }

    fn init_states(&mut self) -> Result<Vec<Vec<f64>>> {
        self.call("init_states", |o| {
            let a: PyReadonlyArray2<f64> = o.call_method0("init_states")?.extract()?;
            let v = a.as_array();
            Ok(v.rows().into_iter().map(|r| r.to_vec()).collect())
        })
    }

    fn model_xml(&mut self) -> Result<String> {
        self.call("model_xml", |o| o.call_method0("model_xml")?.extract())
    }

    fn scene_layout(&mut self) -> Result<SceneLayout> {
        type Joint = (String, i64, usize, usize, usize, usize, String);
        type Obj = (String, String, Vec<String>);
        let (joints, objects, fixtures, nq, nv): (Vec<Joint>, Vec<Obj>, Vec<Obj>, usize, usize) =
            self.call("scene_layout", |o| o.call_method0("scene_layout")?.extract())?;
        let joints = joints
            .into_iter()
            .map(|(name, t, qpos_addr, nq, dof_addr, nv, body)| {
                let kind = JointKind::from_mujoco(t)
                    .ok_or_else(|| SimError::Protocol(format!("joint {name}: unknown MuJoCo joint type {t}")))?;
                Ok(JointSlot { name, kind, qpos_addr, nq, dof_addr, nv, body })
            })
            .collect::<Result<Vec<_>>>()?;
        let obj = |v: Vec<Obj>| {
            v.into_iter().map(|(name, root_body, joints)| SceneObject { name, root_body, joints }).collect()
        };
        Ok(SceneLayout { joints, objects: obj(objects), fixtures: obj(fixtures), nq, nv })
    }

    fn body_poses(&mut self, bodies: &[String]) -> Result<Vec<Pose>> {
        let names = bodies.to_vec();
        self.call("body_poses", |o| {
            let v: Vec<(PyReadonlyArray1<f64>, PyReadonlyArray1<f64>)> =
                o.call_method1("body_poses", (names,))?.extract()?;
            v.iter()
                .map(|(p, q)| {
                    let (p, q) = (p.as_slice()?, q.as_slice()?);
                    Ok(Pose { pos: [p[0], p[1], p[2]], quat_wxyz: [q[0], q[1], q[2], q[3]] })
                })
                .collect()
        })
    }

    fn set_body_poses(&mut self, poses: &[(String, Pose)]) -> Result<()> {
        for (n, p) in poses {
            let q = p.quat_wxyz;
            let norm = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
            if p.pos.iter().chain(q.iter()).any(|v| !v.is_finite()) || norm < 1e-9 {
                return Err(SimError::Invalid(format!("body {n}: pose must be finite with a non-zero quaternion")));
            }
        }
        let names: Vec<String> = poses.iter().map(|(n, _)| n.clone()).collect();
        let rows: Vec<Vec<f64>> =
            poses.iter().map(|(_, p)| p.pos.iter().chain(p.quat_wxyz.iter()).copied().collect()).collect();
        self.call("set_body_poses", |o| o.call_method1("set_body_poses", (names, rows)).map(|_| ()))
    }
}

impl Drop for LocalEnv {
    fn drop(&mut self) {
        let _ = self.call("close", |o| o.call_method0("close").map(|_| ()));
    }
}

/// The tasks of a suite as LIBERO lists them: (name, instruction).
pub fn list_tasks(suite: &str) -> Result<Vec<(String, String)>> {
    with_bridge(|py, m| {
        let v: Vec<(String, String, String, String)> =
            ctx(py, m.call_method1("list_tasks", (suite,)).and_then(|v| v.extract()), &format!("listing {suite}"))?;
        Ok(v.into_iter().map(|(n, l, _, _)| (n, l)).collect())
    })
}

/// The BDDL text of a benchmark task, read without opening its scene (in this process).
pub fn task_bddl(suite: &str, task: &str) -> Result<String> {
    with_bridge(|py, m| {
        ctx(
            py,
            m.call_method1("task_bddl", (suite, task)).and_then(|v| v.extract()),
            &format!("reading the BDDL of {suite}/{task}"),
        )
    })
}
