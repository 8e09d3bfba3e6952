//! The few libmujoco functions the Rust control loop calls, loaded at run time from the venv's
//! `mujoco` wheel (the very `libmujoco.so.2.3.7` robosuite's bindings already loaded into this
//! process, so `dlopen` returns that copy and the loop works on robosuite's own
//! `mjModel` / `mjData`). Loading by path keeps the crate buildable without the venv.
use crate::error::{Result, SimError};
use std::ffi::{c_int, c_void, CString};
use std::path::Path;
use std::sync::OnceLock;

/// `mjtStage::mjSTAGE_VEL`: skip the position and velocity stages.
const MJ_STAGE_VEL: c_int = 2;

/// The MuJoCo version the loop was written and checked against (`mj_version()`).
pub const MUJOCO_VERSION: c_int = 237;

type ModelData = unsafe extern "C" fn(*const c_void, *mut c_void);
type ForwardSkip = unsafe extern "C" fn(*const c_void, *mut c_void, c_int, c_int);
type FullM = unsafe extern "C" fn(*const c_void, *mut f64, *const f64);
type JacSite = unsafe extern "C" fn(*const c_void, *const c_void, *mut f64, *mut f64, c_int);
type Version = unsafe extern "C" fn() -> c_int;

/// Function pointers into libmujoco.
pub struct Mujoco {
    forward: ModelData,
    step: ModelData,
    forward_skip: ForwardSkip,
    check_acc: ModelData,
    euler: ModelData,
    full_m: FullM,
    jac_site: JacSite,
}

static LIB: OnceLock<std::result::Result<Mujoco, String>> = OnceLock::new();

fn sym<T: Copy>(handle: *mut c_void, name: &str, path: &Path) -> std::result::Result<T, String> {
    let c = CString::new(name).map_err(|e| e.to_string())?;
    // SAFETY: dlsym on a live handle; the symbol's C type is the one declared in mujoco.h 2.3.7
    // (`T` is the matching `extern "C" fn` type, pointer-sized).
    let p = unsafe { libc::dlsym(handle, c.as_ptr()) };
    if p.is_null() {
        return Err(format!("{} has no symbol {name}", path.display()));
    }
    debug_assert_eq!(std::mem::size_of::<T>(), std::mem::size_of::<*mut c_void>());
    // SAFETY: see above; function pointers and data pointers have the same size on this platform.
    Ok(unsafe { std::mem::transmute_copy::<*mut c_void, T>(&p) })
}

fn open(path: &Path) -> std::result::Result<Mujoco, String> {
    let c = CString::new(path.as_os_str().as_encoded_bytes()).map_err(|e| e.to_string())?;
    // SAFETY: dlopen of a shared library by path; it stays loaded for the life of the process.
    let handle = unsafe { libc::dlopen(c.as_ptr(), libc::RTLD_NOW | libc::RTLD_LOCAL) };
    if handle.is_null() {
        // SAFETY: dlerror returns a thread-local C string or null.
        let why = unsafe {
            let e = libc::dlerror();
            if e.is_null() {
                "unknown error".to_string()
            } else {
                std::ffi::CStr::from_ptr(e).to_string_lossy().into_owned()
            }
        };
        return Err(format!("cannot load {}: {why}", path.display()));
    }
    let version: Version = sym(handle, "mj_version", path)?;
    // SAFETY: mj_version takes nothing and returns an int.
    let v = unsafe { version() };
    if v != MUJOCO_VERSION {
        return Err(format!(
            "{} is MuJoCo {v}; the Rust control loop mirrors MuJoCo {MUJOCO_VERSION} (use --sim-loop python)",
            path.display()
        ));
    }
    Ok(Mujoco {
        forward: sym(handle, "mj_forward", path)?,
        step: sym(handle, "mj_step", path)?,
        forward_skip: sym(handle, "mj_forwardSkip", path)?,
        check_acc: sym(handle, "mj_checkAcc", path)?,
        euler: sym(handle, "mj_Euler", path)?,
        full_m: sym(handle, "mj_fullM", path)?,
        jac_site: sym(handle, "mj_jacSite", path)?,
    })
}

/// libmujoco at `path`, loaded once per process.
pub fn load(path: &Path) -> Result<&'static Mujoco> {
    LIB.get_or_init(|| open(path)).as_ref().map_err(|e| SimError::Setup(e.clone()))
}

/// Raw `mjModel*` / `mjData*` of one live simulation, valid while robosuite keeps that sim
/// (the bridge hands them out per control step, so a hard reset's new sim is never missed).
#[derive(Clone, Copy)]
pub struct Sim {
    pub model: *const c_void,
    pub data: *mut c_void,
}

impl Mujoco {
    /// # Safety
    /// `sim` must point at a live, matching mjModel / mjData pair.
    pub unsafe fn forward(&self, sim: Sim) {
        (self.forward)(sim.model, sim.data)
    }
    /// # Safety
    /// As [`Mujoco::forward`].
    pub unsafe fn step(&self, sim: Sim) {
        (self.step)(sim.model, sim.data)
    }
    /// `mj_forward` without its position and velocity stages (`mj_forwardSkip(m, d,
    /// mjSTAGE_VEL, 0)`): what `mj_forward` computes when only the controls, or only the
    /// constraint solver's warm start, changed since the last one.
    /// # Safety
    /// As [`Mujoco::forward`].
    pub unsafe fn forward_from_velocity(&self, sim: Sim) {
        (self.forward_skip)(sim.model, sim.data, MJ_STAGE_VEL, 0)
    }
    /// `mj_step` for the Euler integrator when the position and velocity stages in mjData are
    /// current and qpos / qvel are finite (so `mj_checkPos` / `mj_checkVel` would do nothing):
    /// `mj_step`'s own calls after them, with its `mj_forward` started at the acceleration stage.
    /// # Safety
    /// As [`Mujoco::forward`].
    pub unsafe fn step_from_velocity(&self, sim: Sim) {
        (self.forward_skip)(sim.model, sim.data, MJ_STAGE_VEL, 0);
        (self.check_acc)(sim.model, sim.data);
        (self.euler)(sim.model, sim.data)
    }
    /// The dense nv x nv mass matrix from `qM` (`mj_fullM`).
    /// # Safety
    /// As [`Mujoco::forward`]; `dst` has nv * nv values and `qm` is the sim's `qM` (nM values).
    pub unsafe fn full_m(&self, sim: Sim, dst: &mut [f64], qm: *const f64) {
        (self.full_m)(sim.model, dst.as_mut_ptr(), qm)
    }
    /// Translational and rotational Jacobians (3 x nv each, row-major) of a site (`mj_jacSite`).
    /// # Safety
    /// As [`Mujoco::forward`]; `jacp` and `jacr` have 3 * nv values and `site` < nsite.
    pub unsafe fn jac_site(&self, sim: Sim, jacp: &mut [f64], jacr: &mut [f64], site: c_int) {
        (self.jac_site)(sim.model, sim.data, jacp.as_mut_ptr(), jacr.as_mut_ptr(), site)
    }
}
