//! robosuite 1.4.0's `OSC_POSE` controller with LIBERO's configuration (fixed impedance, delta
//! actions, axis-angle orientation deltas, decoupled position / orientation, null-space posture
//! term, gravity and Coriolis compensation), and the Panda gripper's command, as pure functions.
//!
//! Each function mirrors one robosuite function (named in its doc) operation for operation, so
//! that the Rust control loop ends within round-off of robosuite's: the only differences left are
//! the summation order of BLAS calls (numpy's `dot`, LAPACK's inverse and SVD) against
//! nalgebra's. Where robosuite rounds to `f32` (`transform_utils.quat2mat`) the same roundings
//! are made here, because a goal orientation one float32 ulp off moves the arm by ~1e-8.
use nalgebra::{DMatrix, Matrix3, Matrix6, SMatrix, SVector, Vector3, Vector6};

/// Arm joints the OSC controller drives (the Panda's 7).
pub const ARM_DOF: usize = 7;
pub type JointVec = SVector<f64, ARM_DOF>;
pub type JointMat = SMatrix<f64, ARM_DOF, ARM_DOF>;
pub type Jac3 = SMatrix<f64, 3, ARM_DOF>;
pub type Jac6 = SMatrix<f64, 6, ARM_DOF>;

/// The controller's fixed parameters (robosuite's `osc_pose.json` as LIBERO loads it).
#[derive(Debug, Clone, PartialEq)]
pub struct OscGains {
    pub kp: Vector6<f64>,
    pub kd: Vector6<f64>,
    pub input_min: Vector6<f64>,
    pub input_max: Vector6<f64>,
    pub output_min: Vector6<f64>,
    pub output_max: Vector6<f64>,
}

/// What `Controller.update` reads from the simulation after `mj_forward`.
#[derive(Debug, Clone, PartialEq)]
pub struct ArmState {
    pub ee_pos: Vector3<f64>,
    pub ee_ori: Matrix3<f64>,
    pub ee_pos_vel: Vector3<f64>,
    pub ee_ori_vel: Vector3<f64>,
    pub joint_pos: JointVec,
    pub joint_vel: JointVec,
    pub j_pos: Jac3,
    pub j_ori: Jac3,
    pub mass: JointMat,
    /// `qfrc_bias` at the arm's dofs (robosuite's `torque_compensation`).
    pub bias: JointVec,
}

/// `Controller.scale_action`: clip to the input range, map linearly onto the output range.
pub fn scale_action(g: &OscGains, action: &[f64; 6]) -> Vector6<f64> {
    let mut out = Vector6::zeros();
    for i in 0..6 {
        let scale = (g.output_max[i] - g.output_min[i]).abs() / (g.input_max[i] - g.input_min[i]).abs();
        let out_t = (g.output_max[i] + g.output_min[i]) / 2.0;
        let in_t = (g.input_max[i] + g.input_min[i]) / 2.0;
        // np.clip(a, lo, hi) is minimum(maximum(a, lo), hi).
        let a = action[i].max(g.input_min[i]).min(g.input_max[i]);
        out[i] = (a - in_t) * scale + out_t;
    }
    out
}

/// `transform_utils.axisangle2quat`: (x, y, z, w).
pub fn axisangle_to_quat(v: &Vector3<f64>) -> [f64; 4] {
    // np.linalg.norm of a 3-vector is sqrt(dot(v, v)).
    let angle = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    if angle == 0.0 {
        return [0.0, 0.0, 0.0, 1.0];
    }
    let s = (angle / 2.0).sin();
    [v[0] / angle * s, v[1] / angle * s, v[2] / angle * s, (angle / 2.0).cos()]
}

/// `transform_utils.quat2mat` as numba compiles it: the quaternion is rounded to f32, its squared
/// norm accumulated in f64 over f32 products (OpenBLAS's `sdot`), the scaling done in f64 and
/// rounded back to f32, the outer product and the off-diagonal sums in f32, the diagonal in f64.
pub fn quat_to_mat(q_xyzw: &[f64; 4]) -> Matrix3<f64> {
    let q = [q_xyzw[3] as f32, q_xyzw[0] as f32, q_xyzw[1] as f32, q_xyzw[2] as f32];
    let n = q.iter().fold(0.0f64, |acc, &x| acc + f64::from(x * x)) as f32;
    if f64::from(n) < f64::EPSILON * 4.0 {
        return Matrix3::identity();
    }
    let s = (2.0 / f64::from(n)).sqrt();
    let q = q.map(|x| (f64::from(x) * s) as f32);
    let o = |i: usize, j: usize| q[i] * q[j];
    let d = |i: usize, j: usize| 1.0 - f64::from(o(i, i)) - f64::from(o(j, j));
    let f = f64::from;
    Matrix3::new(
        d(2, 3),
        f(o(1, 2) - o(3, 0)),
        f(o(1, 3) + o(2, 0)),
        f(o(1, 2) + o(3, 0)),
        d(1, 3),
        f(o(2, 3) - o(1, 0)),
        f(o(1, 3) - o(2, 0)),
        f(o(2, 3) + o(1, 0)),
        d(1, 2),
    )
}

/// `OSC.set_goal` in delta mode without limits: the new goal (position, orientation). The
/// orientation goal changes only when some rotation delta is non-zero (`math.isclose(x, 0)`).
pub fn set_goal(
    g: &OscGains,
    arm: &ArmState,
    action: &[f64; 6],
    goal_ori: &Matrix3<f64>,
) -> (Vector3<f64>, Matrix3<f64>) {
    let d = scale_action(g, action);
    let rot = Vector3::new(d[3], d[4], d[5]);
    let ori =
        if rot.iter().any(|&x| x != 0.0) { quat_to_mat(&axisangle_to_quat(&rot)) * arm.ee_ori } else { *goal_ori };
    (Vector3::new(d[0], d[1], d[2]) + arm.ee_pos, ori)
}

/// `control_utils.orientation_error`.
pub fn orientation_error(desired: &Matrix3<f64>, current: &Matrix3<f64>) -> Vector3<f64> {
    let c = |m: &Matrix3<f64>, j: usize| Vector3::new(m[(0, j)], m[(1, j)], m[(2, j)]);
    let e =
        c(current, 0).cross(&c(desired, 0)) + c(current, 1).cross(&c(desired, 1)) + c(current, 2).cross(&c(desired, 2));
    e * 0.5
}

/// numpy's `pinv` (SVD, singular values at or below 1e-15 of the largest dropped).
fn pinv(m: DMatrix<f64>) -> DMatrix<f64> {
    let n = m.nrows();
    let svd = m.svd(true, true);
    let cutoff = 1e-15 * svd.singular_values.max();
    svd.pseudo_inverse(cutoff).unwrap_or_else(|_| DMatrix::zeros(n, n))
}

fn pinv3(m: Matrix3<f64>) -> Matrix3<f64> {
    let p = pinv(DMatrix::from_column_slice(3, 3, m.as_slice()));
    Matrix3::from_column_slice(p.as_slice())
}

/// `OSC.run_controller` without interpolators, uncoupled: the joint torques before clipping.
/// `None` when the arm's mass matrix is singular (robosuite's `np.linalg.inv` would raise).
pub fn torques(
    g: &OscGains,
    arm: &ArmState,
    goal_pos: &Vector3<f64>,
    goal_ori: &Matrix3<f64>,
    initial_joint: &JointVec,
) -> Option<JointVec> {
    let ori_err = orientation_error(goal_ori, &arm.ee_ori);
    let pos_err = goal_pos - arm.ee_pos;
    let kp = |i: usize| g.kp[i];
    let kd = |i: usize| g.kd[i];
    let force = Vector3::from_fn(|i, _| pos_err[i] * kp(i) + (-arm.ee_pos_vel[i]) * kd(i));
    let torque = Vector3::from_fn(|i, _| ori_err[i] * kp(i + 3) + (-arm.ee_ori_vel[i]) * kd(i + 3));

    // control_utils.opspace_matrices
    let m_inv = arm.mass.try_inverse()?;
    let mut j_full = Jac6::zeros();
    j_full.fixed_rows_mut::<3>(0).copy_from(&arm.j_pos);
    j_full.fixed_rows_mut::<3>(3).copy_from(&arm.j_ori);
    let lf = pinv(DMatrix::from_column_slice(6, 6, ((j_full * m_inv) * j_full.transpose()).as_slice()));
    let lambda_full = Matrix6::from_column_slice(lf.as_slice());
    let lambda_pos = pinv3((arm.j_pos * m_inv) * arm.j_pos.transpose());
    let lambda_ori = pinv3((arm.j_ori * m_inv) * arm.j_ori.transpose());
    let j_bar = (m_inv * j_full.transpose()) * lambda_full;
    let nullspace = JointMat::identity() - j_bar * j_full;

    let wrench = {
        let (f, t) = (lambda_pos * force, lambda_ori * torque);
        Vector6::new(f[0], f[1], f[2], t[0], t[1], t[2])
    };
    let mut tau = j_full.transpose() * wrench + arm.bias;
    // control_utils.nullspace_torques with joint_kp = 10, critically damped.
    let joint_kp = 10.0f64;
    let joint_kv = joint_kp.sqrt() * 2.0;
    let posture =
        JointVec::from_fn(|i, _| joint_kp * (initial_joint[i] - arm.joint_pos[i]) - joint_kv * arm.joint_vel[i]);
    tau += nullspace.transpose() * (arm.mass * posture);
    Some(tau)
}

/// `np.clip(torques, low, high)`.
pub fn clip(t: &JointVec, low: &JointVec, high: &JointVec) -> JointVec {
    JointVec::from_fn(|i, _| t[i].max(low[i]).min(high[i]))
}

/// `PandaGripper.format_action`: the fingers' command moves by `speed` per substep toward the
/// commanded side (`np.sign`), clipped to [-1, 1]; it is the gripper's only state.
pub fn gripper_command(current: &[f64; 2], action: f64, speed: f64) -> [f64; 2] {
    let sign = if action > 0.0 {
        1.0
    } else if action < 0.0 {
        -1.0
    } else {
        0.0
    };
    let step = |c: f64, dir: f64| (c + dir * speed * sign).clamp(-1.0, 1.0);
    [step(current[0], -1.0), step(current[1], 1.0)]
}

/// `Manipulator.grip_action`'s rescaling of a normalised command onto the actuators' ranges.
pub fn gripper_ctrl(command: &[f64; 2], ranges: &[[f64; 2]; 2]) -> [f64; 2] {
    let one = |c: f64, r: [f64; 2]| 0.5 * (r[1] + r[0]) + 0.5 * (r[1] - r[0]) * c;
    [one(command[0], ranges[0]), one(command[1], ranges[1])]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gains() -> OscGains {
        let v = Vector6::repeat;
        OscGains {
            kp: v(150.0),
            kd: v(2.0 * 150f64.sqrt()),
            input_min: v(-1.0),
            input_max: v(1.0),
            output_min: Vector6::new(-0.05, -0.05, -0.05, -0.5, -0.5, -0.5),
            output_max: Vector6::new(0.05, 0.05, 0.05, 0.5, 0.5, 0.5),
        }
    }

    #[test]
    fn scaling_clips_then_maps_onto_the_output_range() {
        let d = scale_action(&gains(), &[1.0, -2.0, 0.5, 0.0, 1.0, -1.0]);
        assert_eq!(d[0], 0.05);
        assert_eq!(d[1], -0.05);
        assert!((d[2] - 0.025).abs() < 1e-17);
        assert_eq!(d[3], 0.0);
        assert_eq!(d[4], 0.5);
    }

    #[test]
    fn quaternion_matrix_is_a_rotation_about_the_axis() {
        let r = quat_to_mat(&axisangle_to_quat(&Vector3::new(0.0, 0.0, std::f64::consts::FRAC_PI_2)));
        // f32 rounding: within float32 precision of the exact rotation.
        let exact = Matrix3::new(0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0);
        assert!((r - exact).abs().max() < 1e-6, "{r}");
        assert_eq!(quat_to_mat(&[0.0, 0.0, 0.0, 1.0]), Matrix3::identity());
        assert_eq!(quat_to_mat(&[0.0, 0.0, 0.0, 0.0]), Matrix3::identity());
    }

    #[test]
    fn orientation_error_is_the_rotation_vector_for_small_angles() {
        let r = quat_to_mat(&axisangle_to_quat(&Vector3::new(0.01, -0.02, 0.005)));
        let e = orientation_error(&r, &Matrix3::identity());
        assert!((e - Vector3::new(0.01, -0.02, 0.005)).abs().max() < 1e-5, "{e}");
        assert_eq!(orientation_error(&Matrix3::identity(), &Matrix3::identity()), Vector3::zeros());
    }

    #[test]
    fn a_zero_rotation_keeps_the_previous_orientation_goal() {
        let arm = ArmState {
            ee_pos: Vector3::new(0.1, 0.2, 0.3),
            ee_ori: quat_to_mat(&axisangle_to_quat(&Vector3::new(0.3, 0.0, 0.0))),
            ee_pos_vel: Vector3::zeros(),
            ee_ori_vel: Vector3::zeros(),
            joint_pos: JointVec::zeros(),
            joint_vel: JointVec::zeros(),
            j_pos: Jac3::zeros(),
            j_ori: Jac3::zeros(),
            mass: JointMat::identity(),
            bias: JointVec::zeros(),
        };
        let old = Matrix3::identity();
        let (p, o) = set_goal(&gains(), &arm, &[1.0, 0.0, 0.0, 0.0, 0.0, 0.0], &old);
        assert_eq!(o, old);
        assert!((p - Vector3::new(0.15, 0.2, 0.3)).norm() < 1e-15);
        let (_, o) = set_goal(&gains(), &arm, &[0.0, 0.0, 0.0, 0.0, 0.0, 0.2], &old);
        assert_ne!(o, old);
    }

    #[test]
    fn at_the_goal_at_rest_only_gravity_is_compensated() {
        // A well-conditioned arm with the null-space posture at its initial joints.
        let mut j_pos = Jac3::zeros();
        let mut j_ori = Jac3::zeros();
        for i in 0..3 {
            j_pos[(i, i)] = 1.0;
            j_ori[(i, i + 3)] = 1.0;
        }
        let bias = JointVec::from_fn(|i, _| i as f64);
        let arm = ArmState {
            ee_pos: Vector3::new(0.5, 0.0, 1.0),
            ee_ori: Matrix3::identity(),
            ee_pos_vel: Vector3::zeros(),
            ee_ori_vel: Vector3::zeros(),
            joint_pos: JointVec::repeat(0.1),
            joint_vel: JointVec::zeros(),
            j_pos,
            j_ori,
            mass: JointMat::identity() * 2.0,
            bias,
        };
        let t = torques(&gains(), &arm, &arm.ee_pos, &arm.ee_ori, &arm.joint_pos).unwrap();
        assert!((t - bias).abs().max() < 1e-12, "{t}");
        // A position error pushes along the Jacobian's rows.
        let t =
            torques(&gains(), &arm, &(arm.ee_pos + Vector3::new(0.01, 0.0, 0.0)), &arm.ee_ori, &arm.joint_pos).unwrap();
        assert!(t[0] - bias[0] > 0.0);
        assert!(torques(
            &gains(),
            &ArmState { mass: JointMat::zeros(), ..arm },
            &Vector3::zeros(),
            &Matrix3::identity(),
            &JointVec::zeros()
        )
        .is_none());
    }

    #[test]
    fn gripper_command_ramps_by_its_speed_and_saturates() {
        let mut c = [1.0, -1.0];
        c = gripper_command(&c, 1.0, 0.01);
        assert_eq!(c, [0.99, -0.99]);
        c = gripper_command(&c, -1.0, 0.01);
        assert_eq!(c, [1.0, -1.0]);
        assert_eq!(gripper_command(&c, 0.0, 0.01), c);
        assert_eq!(gripper_ctrl(&[1.0, -1.0], &[[0.0, 0.04], [-0.04, 0.0]]), [0.04, -0.04]);
    }
}
