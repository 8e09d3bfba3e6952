//! `vla_lt._native`: the Rust side of the `vla_lt` Python package. The policy is the
//! `policy` crate's [`Session`], exactly what `vla eval` and `vla serve` run; this file only
//! converts Python values (numpy arrays, dicts) at the boundary and releases the GIL while the
//! model runs. The Python side (`vla_lt/__init__.py`) re-exports these names with docstrings;
//! `vla_lt/_native.pyi` types them.
use policy::observation::{ImageIn, AGENTVIEW, EEF_POS, EEF_QUAT, GRIPPER_QPOS, WRIST};
use policy::{LiberoObservation, Orientation, PolicyError, Session};
use pyo3::create_exception;
use pyo3::exceptions::PyException;
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict};
use std::path::PathBuf;

mod demos;

create_exception!(_native, VlaError, PyException, "An error of the vla-lt library; the message is the Rust error's.");
create_exception!(
    _native,
    ObservationError,
    VlaError,
    "An observation the policy cannot take: a missing key, a wrong shape or dtype, a non-finite state."
);

pub(crate) fn to_py(e: PolicyError) -> PyErr {
    match e {
        PolicyError::Input(_) => ObservationError::new_err(e.to_string()),
        _ => VlaError::new_err(e.to_string()),
    }
}

/// One image of the observation dict: a C-contiguous uint8 copy of it, its shape and bytes.
fn image<'py>(
    np: &Bound<'py, PyModule>,
    obs: &Bound<'py, PyDict>,
    key: &str,
) -> PyResult<Option<(Vec<usize>, Bound<'py, PyBytes>)>> {
    let Some(v) = obs.get_item(key)? else { return Ok(None) };
    let a = np.call_method1("asarray", (v,))?;
    let dtype: String = a.getattr("dtype")?.getattr("name")?.extract()?;
    if dtype != "uint8" {
        return Err(ObservationError::new_err(format!("observation: {key} has dtype {dtype}; expected uint8 RGB")));
    }
    let shape: Vec<usize> = a.getattr("shape")?.extract()?;
    let bytes = np.call_method1("ascontiguousarray", (a,))?.call_method0("tobytes")?.cast_into::<PyBytes>()?;
    Ok(Some((shape, bytes)))
}

fn floats(np: &Bound<'_, PyModule>, obs: &Bound<'_, PyDict>, key: &str) -> PyResult<Vec<f64>> {
    let v = obs.get_item(key)?.ok_or_else(|| ObservationError::new_err(format!("observation: missing key {key}")))?;
    let a = np
        .call_method1("asarray", (v, "float64"))
        .map_err(|e| ObservationError::new_err(format!("observation: {key} is not an array of numbers ({e})")))?;
    a.call_method0("ravel")?.call_method0("tolist")?.extract()
}

/// Reads a LIBERO observation dict into the checked, upright observation.
fn observation(
    py: Python<'_>,
    obs: &Bound<'_, PyDict>,
    orientation: Orientation,
    needs_wrist: bool,
) -> PyResult<LiberoObservation> {
    let np = py.import("numpy")?;
    let agent = image(&np, obs, AGENTVIEW)?
        .ok_or_else(|| ObservationError::new_err(format!("observation: missing key {AGENTVIEW}")))?;
    let wrist = if needs_wrist { image(&np, obs, WRIST)? } else { None };
    let (pos, quat, grip) = (floats(&np, obs, EEF_POS)?, floats(&np, obs, EEF_QUAT)?, floats(&np, obs, GRIPPER_QPOS)?);
    let a = ImageIn { shape: &agent.0, data: agent.1.as_bytes() };
    let w = wrist.as_ref().map(|(s, b)| ImageIn { shape: s, data: b.as_bytes() });
    LiberoObservation::new(a, w, &pos, &quat, &grip, orientation, needs_wrist).map_err(to_py)
}

/// K x 7 actions as a float32 numpy array.
fn actions_array<'py>(py: Python<'py>, actions: &[[f32; 7]]) -> PyResult<Bound<'py, PyAny>> {
    let np = py.import("numpy")?;
    let rows: Vec<Vec<f32>> = actions.iter().map(|a| a.to_vec()).collect();
    np.call_method1("array", (rows, "float32"))
}

fn json_to_py<'py>(py: Python<'py>, v: &serde_json::Value) -> PyResult<Bound<'py, PyAny>> {
    py.import("json")?.call_method1("loads", (v.to_string(),))
}

/// A trained vla-lt policy with its checkpoint's preprocessing and chunk execution
/// (`Policy.load(path)`; see the package docstring and `_native.pyi`).
#[pyclass(module = "vla_lt._native", name = "Policy")]
struct PyPolicy {
    session: Session,
    orientation: Orientation,
}

#[pymethods]
impl PyPolicy {
    /// Load a policy directory (a checkpoint, a `vla export` directory, a run directory or its
    /// `last` / `best` file). `images`: "raw" (as LIBERO renders, upside down; flipped here) or
    /// "upright". `threads`: matrix-product threads (default all cores). Raises VlaError.
    #[staticmethod]
    #[pyo3(signature = (path, images = "raw", threads = None))]
    fn load(py: Python<'_>, path: PathBuf, images: &str, threads: Option<usize>) -> PyResult<Self> {
        let orientation: Orientation = images.parse().map_err(to_py)?;
        model::configure_threads(threads, Some(1));
        let session = py.detach(|| Session::load(&path)).map_err(to_py)?;
        Ok(Self { session, orientation })
    }

    /// Start a new episode: drop the queued actions of `act`.
    fn reset(&mut self) {
        self.session.reset();
    }

    /// The (K, 7) float32 chunk for one LIBERO observation dict (agentview_image,
    /// robot0_eye_in_hand_image, robot0_eef_pos, robot0_eef_quat, robot0_gripper_qpos) and an
    /// instruction. Raises ObservationError for a missing key, a wrong shape or dtype, a NaN.
    fn predict<'py>(
        &self,
        py: Python<'py>,
        obs: &Bound<'py, PyDict>,
        instruction: &str,
    ) -> PyResult<Bound<'py, PyAny>> {
        let o = observation(py, obs, self.orientation, self.session.loaded().policy.config().use_wrist)?;
        let chunk = py.detach(|| self.session.predict(&o, instruction)).map_err(to_py)?;
        actions_array(py, &chunk)
    }

    /// The next (7,) action of the episode, executing chunks as the checkpoint's evaluation
    /// does (H actions per query, H = action_horizon). Call reset() first in every episode.
    fn act<'py>(
        &mut self,
        py: Python<'py>,
        obs: &Bound<'py, PyDict>,
        instruction: &str,
    ) -> PyResult<Bound<'py, PyAny>> {
        let o = observation(py, obs, self.orientation, self.session.loaded().policy.config().use_wrist)?;
        let session = &mut self.session;
        let a = py.detach(|| session.act(&o, instruction)).map_err(to_py)?;
        py.import("numpy")?.call_method1("array", (a.to_vec(), "float32"))
    }

    #[getter]
    fn will_query(&self) -> bool {
        self.session.will_query()
    }

    #[getter]
    fn queries(&self) -> usize {
        self.session.queries()
    }

    #[getter]
    fn chunk(&self) -> usize {
        self.session.loaded().policy.config().chunk
    }

    #[getter]
    fn action_horizon(&self) -> Option<usize> {
        self.session.execution().action_horizon
    }

    #[getter]
    fn images(&self) -> &'static str {
        self.orientation.name()
    }

    #[getter]
    fn path(&self) -> String {
        self.session.loaded().dir.display().to_string()
    }

    #[getter]
    fn metadata<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        json_to_py(py, &self.session.metadata())
    }

    fn __repr__(&self) -> String {
        format!("Policy({:?}, {}, images={:?})", self.path(), self.session.execution().describe(), self.images())
    }
}

/// tasks(spec="core"): the tasks of a task set as dicts (id, suite, name, instruction, ...,
/// and the LIBERO-Core Table 1 index and FULL / LT / LT-Shuffled counts).
///
/// The tasks of a task set (`core`, `core:1,8`, `pretrain`, `all`, `suite/name,...`).
#[pyfunction]
#[pyo3(signature = (spec = "core"))]
fn tasks<'py>(py: Python<'py>, spec: &str) -> PyResult<Bound<'py, PyAny>> {
    let list = data::task_set::parse_task_set(spec).map_err(|e| VlaError::new_err(e.to_string()))?;
    let rows: Vec<serde_json::Value> = list
        .iter()
        .map(|t| {
            let core = data::tasks::CORE_TASKS.iter().find(|c| c.task.id() == t.id());
            serde_json::json!({
                "id": t.id(),
                "suite": t.suite.as_str(),
                "suite_index": t.suite_index,
                "name": t.name,
                "instruction": t.instruction,
                "primary_object": t.primary_object,
                "target": t.target,
                "core_index": core.map(|c| c.index),
                "full": core.map(|c| c.full),
                "lt": core.map(|c| c.lt),
                "lt_shuffled": core.map(|c| c.lt_shuffled),
            })
        })
        .collect();
    json_to_py(py, &serde_json::Value::Array(rows))
}

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyPolicy>()?;
    m.add_function(wrap_pyfunction!(tasks, m)?)?;
    m.add_function(wrap_pyfunction!(demos::demo_info, m)?)?;
    m.add_function(wrap_pyfunction!(demos::read_demo, m)?)?;
    m.add("VlaError", m.py().get_type::<VlaError>())?;
    m.add("ObservationError", m.py().get_type::<ObservationError>())?;
    Ok(())
}
