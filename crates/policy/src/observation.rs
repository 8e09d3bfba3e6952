//! LIBERO's observation, as its environments return it, checked and turned into the model's
//! inputs: `agentview_image` and `robot0_eye_in_hand_image` (H x W x 3 u8, square),
//! `robot0_eef_pos` (3), `robot0_eef_quat` (4, x y z w as robosuite gives it) and
//! `robot0_gripper_qpos` (2).
//!
//! Orientation: robosuite renders with OpenGL's bottom-left origin, so a LIBERO environment's
//! frames, and the frames of LIBERO's HDF5 demonstrations, are upside down (rotated 180°).
//! Policies here train and run on upright frames (`sim`'s bridge flips both axes; the dataset
//! readers return upright frames whatever the file's convention), so [`Orientation::Raw`] frames
//! are flipped on both axes before anything else, and [`Orientation::Upright`] ones (openpi's
//! LIBERO client flips them itself) are taken as they are.
use crate::error::{PolicyError, Result};
use crate::inference::Frames;

/// The observation keys, in the order a message names the first missing one.
pub const AGENTVIEW: &str = "agentview_image";
pub const WRIST: &str = "robot0_eye_in_hand_image";
pub const EEF_POS: &str = "robot0_eef_pos";
pub const EEF_QUAT: &str = "robot0_eef_quat";
pub const GRIPPER_QPOS: &str = "robot0_gripper_qpos";

/// Which way up the frames come.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Orientation {
    /// As LIBERO's environments render them and its HDF5 demos store them: upside down.
    Raw,
    /// Already flipped on both axes (what the bridge and the dataset readers give).
    Upright,
}

impl std::str::FromStr for Orientation {
    type Err = PolicyError;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "raw" | "libero" => Ok(Self::Raw),
            "upright" => Ok(Self::Upright),
            _ => Err(PolicyError::Input(format!(
                "image orientation {s:?}: expected \"raw\" (as LIBERO renders) or \"upright\""
            ))),
        }
    }
}

impl Orientation {
    pub fn name(self) -> &'static str {
        match self {
            Self::Raw => "raw",
            Self::Upright => "upright",
        }
    }
}

/// One camera frame as received: its shape and its bytes (row-major H x W x C).
#[derive(Debug, Clone, Copy)]
pub struct ImageIn<'a> {
    pub shape: &'a [usize],
    pub data: &'a [u8],
}

/// A checked observation, frames upright.
#[derive(Debug, Clone, PartialEq)]
pub struct LiberoObservation {
    pub image_size: usize,
    pub agentview: Vec<u8>,
    pub wrist: Option<Vec<u8>>,
    /// `[eef_pos(3), axis_angle(eef_quat)(3), gripper_qpos(2)]`, the datasets' proprio order.
    pub proprio: [f32; model::PROPRIO_DIM],
}

/// robosuite's `quat2axisangle` for an x y z w quaternion, in the same operation order as the
/// bridge's numpy version, so both give the same bits.
pub fn quat_xyzw_to_axis_angle(q: [f64; 4]) -> [f64; 3] {
    let w = q[3].clamp(-1.0, 1.0);
    let den = (1.0 - w * w).sqrt();
    if den < 1e-8 {
        return [0.0; 3];
    }
    let angle = w.acos();
    [q[0] * 2.0 * angle / den, q[1] * 2.0 * angle / den, q[2] * 2.0 * angle / den]
}

fn check_image(key: &str, img: &ImageIn<'_>) -> Result<usize> {
    let s = img.shape;
    if s.len() != 3 || s[2] != 3 || s[0] != s[1] || s[0] == 0 {
        return Err(PolicyError::Input(format!("{key} has shape {s:?}; expected (N, N, 3) uint8 RGB, square")));
    }
    if img.data.len() != s[0] * s[1] * 3 {
        return Err(PolicyError::Input(format!(
            "{key}: shape {s:?} needs {} bytes, got {}",
            s[0] * s[1] * 3,
            img.data.len()
        )));
    }
    Ok(s[0])
}

fn upright(img: &ImageIn<'_>, size: usize, orientation: Orientation) -> Vec<u8> {
    match orientation {
        Orientation::Upright => img.data.to_vec(),
        // Flipping both axes of H x W pixels is reversing the pixel order.
        Orientation::Raw => {
            let mut out = Vec::with_capacity(size * size * 3);
            for px in img.data.chunks_exact(3).rev() {
                out.extend_from_slice(px);
            }
            out
        }
    }
}

fn vector<const N: usize>(key: &str, v: &[f64]) -> Result<[f64; N]> {
    let a: [f64; N] =
        v.try_into().map_err(|_| PolicyError::Input(format!("{key} has {} values; expected {N}", v.len())))?;
    if let Some(i) = a.iter().position(|x| !x.is_finite()) {
        return Err(PolicyError::Input(format!("{key}[{i}] is {}; the state must be finite", a[i])));
    }
    Ok(a)
}

impl LiberoObservation {
    /// Checks the parts of one observation; `wrist` is needed only when `needs_wrist`.
    pub fn new(
        agentview: ImageIn<'_>,
        wrist: Option<ImageIn<'_>>,
        eef_pos: &[f64],
        eef_quat: &[f64],
        gripper_qpos: &[f64],
        orientation: Orientation,
        needs_wrist: bool,
    ) -> Result<Self> {
        let n = check_image(AGENTVIEW, &agentview)?;
        let wrist = match (wrist, needs_wrist) {
            (Some(w), true) => {
                let m = check_image(WRIST, &w)?;
                if m != n {
                    return Err(PolicyError::Input(format!(
                        "{WRIST} is {m}x{m} but {AGENTVIEW} is {n}x{n}; both cameras render at one size"
                    )));
                }
                Some(upright(&w, n, orientation))
            }
            (None, true) => {
                return Err(PolicyError::Input(format!("missing key {WRIST}: this policy uses the wrist camera")))
            }
            (_, false) => None,
        };
        let p = vector::<3>(EEF_POS, eef_pos)?;
        let q = vector::<4>(EEF_QUAT, eef_quat)?;
        let g = vector::<2>(GRIPPER_QPOS, gripper_qpos)?;
        let o = quat_xyzw_to_axis_angle(q);
        Ok(Self {
            image_size: n,
            agentview: upright(&agentview, n, orientation),
            wrist,
            proprio: [p[0], p[1], p[2], o[0], o[1], o[2], g[0], g[1]].map(|v| v as f32),
        })
    }

    /// The model's view of it.
    pub fn frames(&self) -> Frames<'_> {
        Frames {
            image_size: self.image_size,
            agentview: &self.agentview,
            wrist: self.wrist.as_deref(),
            proprio: self.proprio,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn img(shape: &[usize]) -> Vec<u8> {
        (0..shape.iter().product::<usize>()).map(|i| (i % 251) as u8).collect()
    }

    #[test]
    fn raw_frames_are_flipped_on_both_axes_and_upright_ones_kept() {
        let shape = [4, 4, 3];
        let data = img(&shape);
        let im = ImageIn { shape: &shape, data: &data };
        let q = [0.0, 0.0, 0.0, 1.0];
        let raw =
            LiberoObservation::new(im, Some(im), &[1., 2., 3.], &q, &[0.04, -0.04], Orientation::Raw, true).unwrap();
        let up =
            LiberoObservation::new(im, None, &[1., 2., 3.], &q, &[0.04, -0.04], Orientation::Upright, false).unwrap();
        assert_eq!(up.agentview, data);
        assert!(up.wrist.is_none());
        for y in 0..4 {
            for x in 0..4 {
                let at = |v: &[u8], y: usize, x: usize| v[(y * 4 + x) * 3..(y * 4 + x) * 3 + 3].to_vec();
                assert_eq!(at(&raw.agentview, y, x), at(&data, 3 - y, 3 - x));
            }
        }
        assert_eq!(raw.proprio, [1.0, 2.0, 3.0, 0.0, 0.0, 0.0, 0.04, -0.04]);
    }

    #[test]
    fn axis_angle_matches_robosuite() {
        // 90 degrees about z: quat (0, 0, sin 45, cos 45).
        let h = std::f64::consts::FRAC_1_SQRT_2;
        let a = quat_xyzw_to_axis_angle([0.0, 0.0, h, h]);
        assert!(a[0].abs() < 1e-12 && (a[2] - std::f64::consts::FRAC_PI_2).abs() < 1e-12, "{a:?}");
        assert_eq!(quat_xyzw_to_axis_angle([0.0, 0.0, 0.0, 1.0]), [0.0; 3]);
    }

    #[test]
    fn bad_observations_are_refused_by_key() {
        let good = [8, 8, 3];
        let data = img(&good);
        let im = ImageIn { shape: &good, data: &data };
        let q = [0.0, 0.0, 0.0, 1.0];
        let err = |r: Result<LiberoObservation>| r.unwrap_err().to_string();
        let bad_shape = [8, 8, 4];
        let d4 = img(&bad_shape);
        let e = err(LiberoObservation::new(
            ImageIn { shape: &bad_shape, data: &d4 },
            None,
            &[0.; 3],
            &q,
            &[0.; 2],
            Orientation::Raw,
            false,
        ));
        assert!(e.contains(AGENTVIEW) && e.contains("[8, 8, 4]"), "{e}");
        let e = err(LiberoObservation::new(im, None, &[0.; 3], &q, &[0.; 2], Orientation::Raw, true));
        assert!(e.contains("missing key") && e.contains(WRIST), "{e}");
        let e = err(LiberoObservation::new(im, None, &[0., f64::NAN, 0.], &q, &[0.; 2], Orientation::Raw, false));
        assert!(e.contains("robot0_eef_pos[1]") && e.contains("NaN"), "{e}");
        let e = err(LiberoObservation::new(im, None, &[0.; 3], &q[..3], &[0.; 2], Orientation::Raw, false));
        assert!(e.contains(EEF_QUAT) && e.contains("expected 4"), "{e}");
        let small = [4, 4, 3];
        let ds = img(&small);
        let e = err(LiberoObservation::new(
            im,
            Some(ImageIn { shape: &small, data: &ds }),
            &[0.; 3],
            &q,
            &[0.; 2],
            Orientation::Raw,
            true,
        ));
        assert!(e.contains("4x4") && e.contains("8x8"), "{e}");
        assert!("sideways".parse::<Orientation>().is_err());
        assert_eq!("raw".parse::<Orientation>().unwrap(), Orientation::Raw);
    }
}
