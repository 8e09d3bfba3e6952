//! The per-demo dataset schema as a table (name, shape pattern, element kind, required), and
//! the one function that checks a dataset against its entry. The reader checks lazily what it
//! touches; the validator walks the whole table for every demo.

use std::path::Path;

use hdf5::{Dataset, Group};

use super::error::{FormatError, Result};
use super::h5io;
use super::layout::names;

/// Element kind a dataset must have.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Kind {
    /// f32 or f64.
    Float,
    /// u8 (images).
    U8,
    /// any integer, bool or float (rewards, dones).
    Numeric,
}

/// One per-step dataset of a demo group: shape `[T, tail...]`.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Spec {
    pub name: &'static str,
    /// Dimensions after T; `None` is free (D, H, W).
    pub tail: &'static [Option<usize>],
    /// The pattern as messages show it.
    pub expected: &'static str,
    pub kind: Kind,
    pub required: bool,
}

const fn spec(name: &'static str, tail: &'static [Option<usize>], expected: &'static str, kind: Kind) -> Spec {
    Spec { name, tail, expected, kind, required: true }
}

pub(crate) const ACTIONS: Spec = spec(names::ACTIONS, &[Some(7)], "[T,7]", Kind::Float);
pub(crate) const STATES: Spec = spec(names::STATES, &[None], "[T,D]", Kind::Float);
pub(crate) const ROBOT_STATES: Spec = spec(names::ROBOT_STATES, &[Some(9)], "[T,9]", Kind::Float);
pub(crate) const REWARDS: Spec = spec(names::REWARDS, &[], "[T]", Kind::Numeric);
pub(crate) const DONES: Spec = spec(names::DONES, &[], "[T]", Kind::Numeric);
pub(crate) const AGENTVIEW: Spec = spec(names::AGENTVIEW, &[None, None, Some(3)], "[T,H,W,3]", Kind::U8);
pub(crate) const EYE_IN_HAND: Spec =
    Spec { required: false, ..spec(names::EYE_IN_HAND, &[None, None, Some(3)], "[T,H,W,3]", Kind::U8) };
pub(crate) const GRIPPER_STATES: Spec = spec(names::GRIPPER_STATES, &[Some(2)], "[T,2]", Kind::Float);
pub(crate) const JOINT_STATES: Spec = spec(names::JOINT_STATES, &[Some(7)], "[T,7]", Kind::Float);
pub(crate) const EE_STATES: Spec = spec(names::EE_STATES, &[Some(6)], "[T,6]", Kind::Float);
pub(crate) const EE_POS: Spec = spec(names::EE_POS, &[Some(3)], "[T,3]", Kind::Float);
pub(crate) const EE_ORI: Spec = spec(names::EE_ORI, &[Some(3)], "[T,3]", Kind::Float);

/// Every per-step dataset of a demo group.
pub(crate) const ALL: [Spec; 12] = [
    ACTIONS,
    STATES,
    ROBOT_STATES,
    REWARDS,
    DONES,
    AGENTVIEW,
    EYE_IN_HAND,
    GRIPPER_STATES,
    JOINT_STATES,
    EE_STATES,
    EE_POS,
    EE_ORI,
];

/// A dataset that passed its spec.
pub(crate) struct Checked {
    pub ds: Dataset,
    pub shape: Vec<usize>,
    /// Full object name, `data/demo_3/actions`.
    pub obj: String,
}

/// Opens `spec` in demo group `g` (named `gname`) and checks kind, shape pattern and, when
/// `t` is given, the step count. `Ok(None)` only for an absent optional dataset.
pub(crate) fn check(path: &Path, g: &Group, gname: &str, spec: &Spec, t: Option<usize>) -> Result<Option<Checked>> {
    let obj = format!("{gname}/{}", spec.name);
    if !spec.required && !h5io::link_exists(g, spec.name) {
        return Ok(None);
    }
    let ds = h5io::dataset(path, g, spec.name, &obj)?;
    match spec.kind {
        Kind::Float => h5io::require_float(path, &ds, &obj)?,
        Kind::U8 => h5io::require_u8(path, &ds, &obj)?,
        Kind::Numeric => h5io::require_numeric(path, &ds, &obj)?,
    }
    let shape = ds.shape();
    let mut pattern = vec![None];
    pattern.extend_from_slice(spec.tail);
    h5io::check_shape(path, &obj, &shape, &pattern, spec.expected)?;
    if shape[1..].contains(&0) {
        return Err(FormatError::Shape {
            path: path.into(),
            object: obj,
            expected: format!("{} with non-zero dimensions", spec.expected),
            found: super::error::shape_str(&shape),
        });
    }
    if let Some(t) = t {
        if shape[0] != t {
            return Err(FormatError::inconsistent(
                path,
                &obj,
                format!("has {} steps but {gname}/actions has {t}", shape[0]),
            ));
        }
    }
    Ok(Some(Checked { ds, shape, obj }))
}

/// Like `check` for a required spec: never `None`.
pub(crate) fn required(path: &Path, g: &Group, gname: &str, spec: &Spec, t: Option<usize>) -> Result<Checked> {
    check(path, g, gname, spec, t)?
        .ok_or_else(|| FormatError::missing(path, &format!("{gname}/{}", spec.name), "dataset"))
}
