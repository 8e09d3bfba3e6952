//! Pose-servo helpers for the scripted experts: turn a target end-effector pose into one of
//! LIBERO's OSC_POSE delta actions.
//!
//! The controller reads a 7-D action in [-1, 1]: a position delta (1 unit = 0.05 m), a rotation
//! delta as a world-frame axis-angle vector (1 unit = 0.5 rad), applied once per 20 Hz step, and
//! the gripper (-1 open, +1 close). A proportional servo that asks for the whole remaining error
//! each step (clipped) converges geometrically and never overshoots by more than the OSC lag.
use nalgebra::{Quaternion, UnitQuaternion, Vector3};

/// Metres per unit of translation action (OSC_POSE `output_max` for position).
pub const POS_SCALE: f64 = 0.05;
/// Radians per unit of rotation action (OSC_POSE `output_max` for orientation).
pub const ROT_SCALE: f64 = 0.5;
/// Gripper commands.
pub const OPEN: f32 = -1.0;
pub const CLOSE: f32 = 1.0;

/// The end-effector quaternion of an observation (xyzw, robosuite's convention) as a rotation.
pub fn quat_from_xyzw(q: [f64; 4]) -> UnitQuaternion<f64> {
    UnitQuaternion::from_quaternion(Quaternion::new(q[3], q[0], q[1], q[2]))
}

/// A MuJoCo quaternion (wxyz, as in qpos and [`crate::Pose`]) as a rotation.
pub fn quat_from_wxyz(q: [f64; 4]) -> UnitQuaternion<f64> {
    UnitQuaternion::from_quaternion(Quaternion::new(q[0], q[1], q[2], q[3]))
}

/// The top-down grasp orientation: the tool z axis points down (180° about world x) and the
/// fingers close along world y. This is the Panda's home orientation in LIBERO, up to ~3° pitch.
pub fn top_down() -> UnitQuaternion<f64> {
    UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
}

/// The top-down orientation turned by `yaw` about world z (fingers then close along
/// (−sin yaw, cos yaw, 0)) and then pitched by `pitch` about world y (+90° points the tool at −x).
pub fn grasp_orientation(yaw: f64, pitch: f64) -> UnitQuaternion<f64> {
    let rz = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw);
    let ry = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), pitch);
    ry * rz * top_down()
}

/// Yaw of a rotation about world z (radians, in (−π, π]).
pub fn yaw_of(q: &UnitQuaternion<f64>) -> f64 {
    q.euler_angles().2
}

/// Translation part of an action: the remaining error in action units, scaled down (keeping its
/// direction) so that its norm is at most `speed` (≤ 1); each component then lies in [-1, 1].
pub fn translation_action(ee: [f64; 3], target: [f64; 3], speed: f64) -> [f64; 3] {
    let e = Vector3::new(target[0] - ee[0], target[1] - ee[1], target[2] - ee[2]) / POS_SCALE;
    let cap = speed.clamp(0.0, 1.0);
    let n = e.norm();
    let e = if n > cap && n > 0.0 { e * (cap / n) } else { e };
    [e.x.clamp(-1.0, 1.0), e.y.clamp(-1.0, 1.0), e.z.clamp(-1.0, 1.0)]
}

/// Translation action with the height servoed on its own: the horizontal error is norm-capped at
/// `speed` and the vertical one clipped to [-1, 1] independently. For pushing along the table:
/// with one norm cap over all three axes a far horizontal goal squashes the height correction to
/// almost nothing, and the hand drifts up while it moves.
pub fn translation_action_split(ee: [f64; 3], target: [f64; 3], speed: f64) -> [f64; 3] {
    let h = translation_action([ee[0], ee[1], 0.0], [target[0], target[1], 0.0], speed);
    [h[0], h[1], ((target[2] - ee[2]) / POS_SCALE).clamp(-1.0, 1.0)]
}

/// World-frame rotation vector taking `current` to `target` along the shortest path (radians).
pub fn rotation_error(current: &UnitQuaternion<f64>, target: &UnitQuaternion<f64>) -> Vector3<f64> {
    (target * current.inverse()).scaled_axis()
}

/// Rotation part of an action: the rotation-vector error in action units, norm-capped at `speed`.
pub fn rotation_action(current: &UnitQuaternion<f64>, target: &UnitQuaternion<f64>, speed: f64) -> [f64; 3] {
    let e = rotation_error(current, target) / ROT_SCALE;
    let cap = speed.clamp(0.0, 1.0);
    let n = e.norm();
    let e = if n > cap && n > 0.0 { e * (cap / n) } else { e };
    [e.x.clamp(-1.0, 1.0), e.y.clamp(-1.0, 1.0), e.z.clamp(-1.0, 1.0)]
}

/// A full 7-D action from its parts, as f32 in [-1, 1].
pub fn compose(t: [f64; 3], r: [f64; 3], gripper: f32) -> [f32; 7] {
    let c = |v: f64| v.clamp(-1.0, 1.0) as f32;
    [c(t[0]), c(t[1]), c(t[2]), c(r[0]), c(r[1]), c(r[2]), gripper.clamp(-1.0, 1.0)]
}

/// Euclidean distance between two points.
pub fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// Horizontal (xy) distance between two points.
pub fn dist_xy(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

/// `a + b`, component-wise.
pub fn add(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

/// `a - b`, component-wise.
pub fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::{FRAC_PI_2, PI};

    #[test]
    fn translation_is_capped_and_keeps_direction() {
        let a = translation_action([0.0; 3], [0.3, 0.4, 0.0], 1.0);
        assert!((a[0] - 0.6).abs() < 1e-12 && (a[1] - 0.8).abs() < 1e-12 && a[2] == 0.0, "{a:?}");
        let a = translation_action([0.0; 3], [0.3, 0.4, 0.0], 0.5);
        assert!((a[0] - 0.3).abs() < 1e-12 && (a[1] - 0.4).abs() < 1e-12, "{a:?}");
        // A small error is asked for in full: 1 cm is 0.2 units.
        let a = translation_action([0.0; 3], [0.0, 0.0, -0.01], 1.0);
        assert!((a[2] + 0.2).abs() < 1e-12, "{a:?}");
    }

    #[test]
    fn split_translation_keeps_the_height_correction() {
        let joint = translation_action([0.0; 3], [0.2, 0.0, -0.01], 0.5);
        let split = translation_action_split([0.0; 3], [0.2, 0.0, -0.01], 0.5);
        assert!(joint[2].abs() < 0.03, "{joint:?}");
        assert!((split[2] + 0.2).abs() < 1e-12 && (split[0] - 0.5).abs() < 1e-12, "{split:?}");
    }

    #[test]
    fn rotation_error_is_shortest_and_world_frame() {
        let cur = top_down();
        let tgt = grasp_orientation(FRAC_PI_2, 0.0);
        let e = rotation_error(&cur, &tgt);
        assert!((e.z - FRAC_PI_2).abs() < 1e-9 && e.x.abs() < 1e-9 && e.y.abs() < 1e-9, "{e:?}");
        // The same orientation written with the opposite quaternion sign gives no error.
        let neg = UnitQuaternion::new_unchecked(-cur.into_inner());
        assert!(rotation_error(&neg, &cur).norm() < 1e-9);
        let r = rotation_action(&cur, &tgt, 1.0);
        assert!((r[2] - 1.0).abs() < 1e-9, "{r:?}");
    }

    #[test]
    fn pitch_plus_90_points_the_tool_at_minus_x() {
        let q = grasp_orientation(0.0, FRAC_PI_2);
        let tool = q * Vector3::z();
        assert!((tool.x + 1.0).abs() < 1e-9 && tool.y.abs() < 1e-9 && tool.z.abs() < 1e-9, "{tool:?}");
        let down = top_down() * Vector3::z();
        assert!((down.z + 1.0).abs() < 1e-9);
    }

    #[test]
    fn yaw_turns_the_finger_axis() {
        // Fingers close along the tool y axis: world y at yaw 0, world −x at yaw +90°.
        let f0 = grasp_orientation(0.0, 0.0) * Vector3::y();
        assert!((f0.y.abs() - 1.0).abs() < 1e-9, "{f0:?}");
        let f90 = grasp_orientation(FRAC_PI_2, 0.0) * Vector3::y();
        assert!((f90.x.abs() - 1.0).abs() < 1e-9, "{f90:?}");
        assert!((yaw_of(&UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.3)) - 0.3).abs() < 1e-12);
        assert!(yaw_of(&UnitQuaternion::from_axis_angle(&Vector3::z_axis(), PI)).abs() > 3.1);
    }

    #[test]
    fn observation_quaternion_conventions_agree() {
        let q = grasp_orientation(0.4, 0.2);
        let c = q.coords; // (i, j, k, w)
        let xyzw = quat_from_xyzw([c.x, c.y, c.z, c.w]);
        let wxyz = quat_from_wxyz([c.w, c.x, c.y, c.z]);
        assert!(rotation_error(&xyzw, &q).norm() < 1e-12 && rotation_error(&wxyz, &q).norm() < 1e-12);
    }

    #[test]
    fn compose_clips() {
        let a = compose([2.0, -2.0, 0.5], [0.0, 0.0, 3.0], CLOSE);
        assert_eq!(a, [1.0, -1.0, 0.5, 0.0, 0.0, 1.0, 1.0]);
    }
}
