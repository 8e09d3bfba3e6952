//! LIBERO / robomimic HDF5 demonstration files read into numpy through `data::format`, the
//! reader training uses (official LIBERO files and ours alike).
use crate::VlaError;
use data::format::{DatasetReader, Image};
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict};
use std::path::{Path, PathBuf};

fn open(path: &PathBuf) -> PyResult<DatasetReader> {
    DatasetReader::open(path).map_err(|e| VlaError::new_err(format!("{}: {e}", path.display())))
}

fn fail(path: &Path, e: impl std::fmt::Display) -> PyErr {
    VlaError::new_err(format!("{}: {e}", path.display()))
}

/// A numpy array of `dtype` and `shape` over `bytes` (little-endian), copied so it is writable.
fn array<'py>(py: Python<'py>, bytes: Vec<u8>, dtype: &str, shape: Vec<usize>) -> PyResult<Bound<'py, PyAny>> {
    let np = py.import("numpy")?;
    let b = PyBytes::new(py, &bytes);
    np.call_method1("frombuffer", (b, dtype))?.call_method1("reshape", (shape,))?.call_method0("copy")
}

fn rows_f64<'py, const N: usize>(py: Python<'py>, rows: &[[f64; N]]) -> PyResult<Bound<'py, PyAny>> {
    let bytes = rows.iter().flatten().flat_map(|v| v.to_le_bytes()).collect();
    array(py, bytes, "<f8", vec![rows.len(), N])
}

fn frames<'py>(py: Python<'py>, imgs: &mut [Image], upright: bool) -> PyResult<Bound<'py, PyAny>> {
    let (h, w) = imgs.first().map(|i| (i.h, i.w)).unwrap_or((0, 0));
    let mut bytes = Vec::with_capacity(imgs.len() * h * w * 3);
    for img in imgs.iter_mut() {
        if !upright {
            img.rotate_180();
        }
        bytes.extend_from_slice(&img.data);
    }
    array(py, bytes, "|u1", vec![imgs.len(), h, w, 3])
}

fn index_of(r: &DatasetReader, path: &Path, demo: &Bound<'_, PyAny>) -> PyResult<usize> {
    let names = r.demo_names();
    if let Ok(i) = demo.extract::<usize>() {
        if i < names.len() {
            return Ok(i);
        }
        return Err(fail(path, format!("demo index {i} out of range: the file has {} demos", names.len())));
    }
    let name: String = demo.extract()?;
    names
        .iter()
        .position(|n| *n == name)
        .ok_or_else(|| fail(path, format!("no demo named {name:?} (demos: {})", names.join(", "))))
}

/// demo_info(path): a LIBERO HDF5 file's demos (names, lengths) and task.
#[pyfunction]
pub fn demo_info<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, PyAny>> {
    let r = open(&path)?;
    let d = PyDict::new(py);
    d.set_item("demos", r.demo_names())?;
    let lens: Vec<usize> =
        (0..r.num_demos()).map(|i| r.demo_len(i)).collect::<Result<_, _>>().map_err(|e| fail(&path, e))?;
    d.set_item("lengths", lens)?;
    let info = &r.header().problem_info;
    d.set_item("language_instruction", info.get("language_instruction").and_then(|v| v.as_str()))?;
    d.set_item("problem_name", info.get("problem_name").and_then(|v| v.as_str()))?;
    d.set_item("bddl_file_name", &r.header().bddl_file_name)?;
    Ok(d.into_any())
}

/// read_demo(path, demo=0, upright=True): one demonstration as numpy arrays under LIBERO's
/// names (actions, agentview_rgb, eye_in_hand_rgb, ee_states, ...), frames upright unless
/// upright=False (LIBERO's upside-down convention).
#[pyfunction]
#[pyo3(signature = (path, demo = None, upright = true))]
pub fn read_demo<'py>(
    py: Python<'py>,
    path: PathBuf,
    demo: Option<Bound<'py, PyAny>>,
    upright: bool,
) -> PyResult<Bound<'py, PyAny>> {
    let r = open(&path)?;
    let i = match &demo {
        Some(d) => index_of(&r, &path, d)?,
        None => 0,
    };
    let mut dm = py.detach(|| r.read_demo(i)).map_err(|e| fail(&path, e))?;
    let d = PyDict::new(py);
    d.set_item("name", r.demo_names()[i])?;
    d.set_item("actions", rows_f64(py, &dm.actions)?)?;
    d.set_item("agentview_rgb", frames(py, &mut dm.agentview, upright)?)?;
    if let Some(w) = dm.eye_in_hand.as_mut() {
        d.set_item("eye_in_hand_rgb", frames(py, w, upright)?)?;
    }
    d.set_item("ee_states", rows_f64(py, &dm.ee_states)?)?;
    d.set_item("gripper_states", rows_f64(py, &dm.gripper_states)?)?;
    d.set_item("joint_states", rows_f64(py, &dm.joint_states)?)?;
    d.set_item("robot_states", rows_f64(py, &dm.robot_states)?)?;
    let width = dm.states.first().map_or(0, |s| s.len());
    let states: Vec<u8> = dm.states.iter().flatten().flat_map(|v| v.to_le_bytes()).collect();
    d.set_item("states", array(py, states, "<f8", vec![dm.states.len(), width])?)?;
    d.set_item("rewards", array(py, dm.rewards.clone(), "|u1", vec![dm.rewards.len()])?)?;
    d.set_item("dones", array(py, dm.dones.clone(), "|u1", vec![dm.dones.len()])?)?;
    let init: Vec<u8> = dm.init_state.iter().flat_map(|v| v.to_le_bytes()).collect();
    d.set_item("init_state", array(py, init, "<f8", vec![dm.init_state.len()])?)?;
    d.set_item("model_file", &dm.model_file)?;
    d.set_item("language_instruction", r.header().problem_info.get("language_instruction").and_then(|v| v.as_str()))?;
    Ok(d.into_any())
}
