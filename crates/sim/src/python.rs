//! The embedded interpreter: finds the project's venv, sets the rendering backend before Python
//! starts, puts the venv's site-packages on `sys.path`, and loads the bridge module
//! (`python/vla_bridge.py`, compiled into the binary). Exceptions are turned into [`SimError`]s
//! carrying the formatted Python traceback.
use crate::error::{Result, SimError};
use pyo3::prelude::*;
use pyo3::types::PyModule;
use std::ffi::CString;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

const BRIDGE_SRC: &str = include_str!("../python/vla_bridge.py");
/// Compiled scenes kept on disk (`python/vla_scene_cache.py`), imported by the bridge.
const SCENE_CACHE_SRC: &str = include_str!("../python/vla_scene_cache.py");
/// Environment variable that overrides the venv location.
pub const VENV_ENV: &str = "VLA_VENV";

static BRIDGE: OnceLock<std::result::Result<Py<PyModule>, String>> = OnceLock::new();

/// The venv's `site-packages` directory: `$VLA_VENV`, else `.venv` in the first ancestor of the
/// executable or of the working directory that has one.
pub fn find_site_packages() -> Result<PathBuf> {
    let mut roots: Vec<PathBuf> = Vec::new();
    if let Ok(v) = std::env::var(VENV_ENV) {
        let p = PathBuf::from(v);
        return site_packages_in(&p)
            .ok_or_else(|| SimError::Setup(format!("{VENV_ENV}={} has no lib/python3.*/site-packages", p.display())));
    }
    if let Ok(exe) = std::env::current_exe() {
        roots.extend(exe.ancestors().skip(1).map(|a| a.join(".venv")));
    }
    if let Ok(cwd) = std::env::current_dir() {
        roots.extend(cwd.ancestors().map(|a| a.join(".venv")));
    }
    roots.iter().find_map(|r| site_packages_in(r)).ok_or_else(|| {
        SimError::Setup("no project venv (.venv) found next to the executable or the working directory".into())
    })
}

fn site_packages_in(venv: &Path) -> Option<PathBuf> {
    let lib = venv.join("lib");
    let entries = std::fs::read_dir(&lib).ok()?;
    let mut dirs: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.file_name().and_then(|n| n.to_str()).is_some_and(|n| n.starts_with("python3")))
        .map(|p| p.join("site-packages"))
        .filter(|p| p.is_dir())
        .collect();
    dirs.sort();
    dirs.pop()
}

/// Formats a Python exception with its traceback.
pub fn format_err(py: Python<'_>, err: &PyErr) -> String {
    let tb = py.import("traceback").and_then(|tb| {
        let lines = tb.call_method1("format_exception", (err.clone_ref(py),))?;
        let joined: String = lines.extract::<Vec<String>>()?.concat();
        Ok(joined)
    });
    match tb {
        Ok(s) => s.trim_end().to_string(),
        Err(_) => err.to_string(),
    }
}

/// Converts a `PyResult` into our error type, naming what was being done.
pub fn ctx<T>(py: Python<'_>, r: PyResult<T>, context: &str) -> Result<T> {
    r.map_err(|e| {
        let message = format_err(py, &e);
        if e.is_instance_of::<pyo3::exceptions::PyValueError>(py)
            || e.is_instance_of::<pyo3::exceptions::PyIndexError>(py)
            || e.is_instance_of::<pyo3::exceptions::PyKeyError>(py)
        {
            let short = e.value(py).to_string();
            SimError::Invalid(format!("{context}: {short}"))
        } else {
            SimError::Python { context: context.to_string(), message }
        }
    })
}

fn init_bridge() -> std::result::Result<Py<PyModule>, String> {
    let site = find_site_packages().map_err(|e| e.to_string())?;
    // Rendering backend and quiet logs must be set before robosuite is imported.
    // SAFETY: called once, before the interpreter (or any other thread of ours) reads the environment.
    unsafe {
        if std::env::var_os("MUJOCO_GL").is_none() {
            std::env::set_var("MUJOCO_GL", "egl");
        }
        if std::env::var_os("PYOPENGL_PLATFORM").is_none() {
            std::env::set_var("PYOPENGL_PLATFORM", std::env::var("MUJOCO_GL").unwrap_or_else(|_| "egl".into()));
        }
    }
    Python::attach(|py| {
        let run = || -> PyResult<Py<PyModule>> {
            let site_mod = py.import("site")?;
            site_mod.call_method1("addsitedir", (site.to_string_lossy().to_string(),))?;
            // robosuite logs its macro-file warnings at import; keep them out of our output.
            let logging = py.import("logging")?;
            let logger = logging.call_method1("getLogger", ("robosuite_logs",))?;
            logger.call_method1("setLevel", (40,))?;
            let source = |s: &str| CString::new(s).map_err(|e| pyo3::exceptions::PyValueError::new_err(e.to_string()));
            // Made first, so that the bridge's `import vla_scene_cache` finds it in sys.modules.
            PyModule::from_code(py, &source(SCENE_CACHE_SRC)?, c"vla_scene_cache.py", c"vla_scene_cache")?;
            let m = PyModule::from_code(py, &source(BRIDGE_SRC)?, c"vla_bridge.py", c"vla_bridge")?;
            // Fail early and clearly if LIBERO itself is missing.
            py.import("libero.libero.envs")?;
            Ok(m.unbind())
        };
        run().map_err(|e| {
            let msg = format_err(py, &e);
            if e.is_instance_of::<pyo3::exceptions::PyImportError>(py) {
                format!("cannot import LIBERO from {}: {msg}\nRun scripts/setup.sh to create the project's Python environment (or set VLA_VENV).", site.display())
            } else {
                format!("initialising the LIBERO bridge failed: {msg}")
            }
        })
    })
}

/// Runs `f` with the bridge module, initialising the interpreter on first use.
pub fn with_bridge<R>(f: impl FnOnce(Python<'_>, &Bound<'_, PyModule>) -> Result<R>) -> Result<R> {
    let m = BRIDGE.get_or_init(init_bridge).as_ref().map_err(|e| SimError::Setup(e.clone()))?;
    Python::attach(|py| f(py, m.bind(py)))
}
