//! Carrying a flattened MuJoCo state `[time, qpos, qvel]` between two scenes by joint name
//! (paper §IV Step 2: the grafted scene starts where the head demo started). The grafted scene
//! has the same robot, fixtures and other objects as the head scene but one object swapped, and
//! MuJoCo numbers joints in model order, so copying the vector as is scrambles the scene while
//! being accepted silently (same length). Every mismatch is an error naming the joint.
use super::{GraftError, GraftResult};
use crate::obs::{JointKind, Pose, SceneLayout};
use std::collections::HashSet;
use std::ops::Range;

fn slices(layout: &SceneLayout, name: &str, what: &str) -> GraftResult<(Range<usize>, Range<usize>)> {
    let j = layout.joint(name).ok_or_else(|| GraftError::State(format!("the {what} scene has no joint {name}")))?;
    let q = 1 + j.qpos_addr..1 + j.qpos_addr + j.nq;
    let v = 1 + layout.nq + j.dof_addr..1 + layout.nq + j.dof_addr + j.nv;
    if q.end > 1 + layout.nq || v.end > layout.state_len() {
        return Err(GraftError::State(format!(
            "joint {name} lies outside the {what} layout (nq {}, nv {})",
            layout.nq, layout.nv
        )));
    }
    Ok((q, v))
}

fn check_len(layout: &SceneLayout, state: &[f64], what: &str) -> GraftResult<()> {
    if state.len() != layout.state_len() {
        return Err(GraftError::State(format!(
            "the {what} state has {} values, its layout needs 1 + {} + {} = {}",
            state.len(),
            layout.nq,
            layout.nv,
            layout.state_len()
        )));
    }
    Ok(())
}

/// Carries `src_state` into the scene of `dst`: every `dst` joint not in `keep` takes the qpos and
/// qvel of the `src` joint of the same name; `keep` joints keep `dst_state`'s values; every `src`
/// joint must be carried or listed in `drop`; time comes from `src_state`.
pub fn map_state_by_joint_name(
    src: &SceneLayout,
    src_state: &[f64],
    dst: &SceneLayout,
    dst_state: &[f64],
    keep: &[&str],
    drop: &[&str],
) -> GraftResult<Vec<f64>> {
    check_len(src, src_state, "source")?;
    check_len(dst, dst_state, "destination")?;
    let mut out = dst_state.to_vec();
    out[0] = src_state[0];
    let mut carried = HashSet::new();
    for j in dst.joints.iter().filter(|j| !keep.contains(&j.name.as_str())) {
        let s = src.joint(&j.name).ok_or_else(|| {
            GraftError::State(format!(
                "joint {} of the grafted scene has no counterpart in the source scene and is not kept",
                j.name
            ))
        })?;
        if (s.kind, s.nq, s.nv) != (j.kind, j.nq, j.nv) {
            return Err(GraftError::State(format!(
                "joint {} is {:?} in the source scene but {:?} in the grafted one",
                j.name, s.kind, j.kind
            )));
        }
        let (sq, sv) = slices(src, &j.name, "source")?;
        let (dq, dv) = slices(dst, &j.name, "destination")?;
        out[dq].copy_from_slice(&src_state[sq]);
        out[dv].copy_from_slice(&src_state[sv]);
        carried.insert(j.name.as_str());
    }
    if let Some(lost) =
        src.joints.iter().find(|j| !carried.contains(j.name.as_str()) && !drop.contains(&j.name.as_str()))
    {
        return Err(GraftError::State(format!(
            "joint {} of the source scene has no place in the grafted scene",
            lost.name
        )));
    }
    Ok(out)
}

/// Pose of a free joint in a flattened state (quaternion wxyz, MuJoCo's qpos convention).
pub fn free_joint_pose(layout: &SceneLayout, state: &[f64], joint: &str) -> GraftResult<Pose> {
    check_len(layout, state, "given")?;
    let j = layout.joint(joint).ok_or_else(|| GraftError::State(format!("no joint {joint}")))?;
    if j.kind != JointKind::Free {
        return Err(GraftError::State(format!("joint {joint} is {:?}, not a free joint", j.kind)));
    }
    let (q, _) = slices(layout, joint, "given")?;
    let v = &state[q];
    Ok(Pose { pos: [v[0], v[1], v[2]], quat_wxyz: [v[3], v[4], v[5], v[6]] })
}

/// Puts a free joint at `pose` with zero velocity.
pub fn set_free_joint(layout: &SceneLayout, state: &mut [f64], joint: &str, pose: &Pose) -> GraftResult<()> {
    free_joint_pose(layout, state, joint)?;
    let (q, v) = slices(layout, joint, "given")?;
    let vals: Vec<f64> = pose.pos.iter().chain(pose.quat_wxyz.iter()).copied().collect();
    state[q].copy_from_slice(&vals);
    state[v].iter_mut().for_each(|x| *x = 0.0);
    Ok(())
}

/// The free joint of a scene object (LIBERO objects have one, `<name>_joint0`).
pub fn object_free_joint<'l>(layout: &'l SceneLayout, object: &str) -> GraftResult<&'l str> {
    let o = layout.object(object).ok_or_else(|| GraftError::State(format!("the scene has no object {object}")))?;
    o.joints
        .iter()
        .find(|j| layout.joint(j).is_some_and(|s| s.kind == JointKind::Free))
        .map(String::as_str)
        .ok_or_else(|| GraftError::State(format!("object {object} has no free joint")))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::obs::{JointSlot, SceneObject};

    /// A layout from (name, kind) in model order, addresses packed like MuJoCo does.
    fn layout(joints: &[(&str, JointKind)]) -> SceneLayout {
        let (mut q, mut v, mut out) = (0, 0, Vec::new());
        for (name, kind) in joints {
            let (nq, nv) = match kind {
                JointKind::Free => (7, 6),
                JointKind::Ball => (4, 3),
                _ => (1, 1),
            };
            out.push(JointSlot {
                name: name.to_string(),
                kind: *kind,
                qpos_addr: q,
                nq,
                dof_addr: v,
                nv,
                body: format!("{name}_body"),
            });
            q += nq;
            v += nv;
        }
        let objects = joints
            .iter()
            .filter(|(_, k)| *k == JointKind::Free)
            .map(|(n, _)| SceneObject {
                name: n.trim_end_matches("_joint0").into(),
                root_body: format!("{n}_body"),
                joints: vec![n.to_string()],
            })
            .collect();
        SceneLayout { joints: out, objects, fixtures: vec![], nq: q, nv: v }
    }

    /// A state whose every value encodes (joint index in `names`, component).
    fn state(l: &SceneLayout, tag: f64) -> Vec<f64> {
        let mut s = vec![tag; l.state_len()];
        for (i, j) in l.joints.iter().enumerate() {
            for k in 0..j.nq {
                s[1 + j.qpos_addr + k] = tag + (i * 100 + k) as f64;
            }
            for k in 0..j.nv {
                s[1 + l.nq + j.dof_addr + k] = tag + (i * 100 + 50 + k) as f64;
            }
        }
        s
    }

    use JointKind::{Free, Hinge, Slide};

    #[test]
    fn maps_by_name_across_a_swapped_object() {
        // Head: robot, bowl (head object), cookies, plate, drawer. Graft: ketchup where the bowl was
        // removed, added at the end, so everything after it shifts by one free joint.
        let head = layout(&[
            ("arm", Hinge),
            ("finger", Slide),
            ("bowl_joint0", Free),
            ("cookies_joint0", Free),
            ("plate_joint0", Free),
            ("drawer", Slide),
        ]);
        let graft = layout(&[
            ("arm", Hinge),
            ("finger", Slide),
            ("cookies_joint0", Free),
            ("plate_joint0", Free),
            ("ketchup_joint0", Free),
            ("drawer", Slide),
        ]);
        assert_eq!(head.state_len(), graft.state_len(), "same length, different order");
        let hs = state(&head, 0.0);
        let gs = state(&graft, 10_000.0);
        let out = map_state_by_joint_name(&head, &hs, &graft, &gs, &["ketchup_joint0"], &["bowl_joint0"]).unwrap();
        assert_eq!(out[0], hs[0], "time from the source");
        for name in ["arm", "finger", "cookies_joint0", "plate_joint0", "drawer"] {
            let a = free_or_any(&head, &hs, name);
            let b = free_or_any(&graft, &out, name);
            assert_eq!(a, b, "{name}");
        }
        assert_eq!(free_or_any(&graft, &out, "ketchup_joint0"), free_or_any(&graft, &gs, "ketchup_joint0"), "kept");
        // The naive copy would have been wrong.
        assert_ne!(free_or_any(&graft, &hs, "plate_joint0"), free_or_any(&head, &hs, "plate_joint0"));

        let mut out = out;
        let p = Pose { pos: [0.1, 0.2, 0.9], quat_wxyz: [1.0, 0.0, 0.0, 0.0] };
        set_free_joint(&graft, &mut out, "ketchup_joint0", &p).unwrap();
        assert_eq!(free_joint_pose(&graft, &out, "ketchup_joint0").unwrap(), p);
        let (_, v) = slices(&graft, "ketchup_joint0", "x").unwrap();
        assert!(out[v].iter().all(|&x| x == 0.0));
        assert_eq!(object_free_joint(&graft, "ketchup").unwrap(), "ketchup_joint0");
    }

    fn free_or_any(l: &SceneLayout, s: &[f64], name: &str) -> (Vec<f64>, Vec<f64>) {
        let (q, v) = slices(l, name, "x").unwrap();
        (s[q].to_vec(), s[v].to_vec())
    }

    #[test]
    fn mismatches_name_the_joint() {
        let head = layout(&[("arm", Hinge), ("bowl_joint0", Free)]);
        let graft = layout(&[("arm", Hinge), ("ketchup_joint0", Free)]);
        let (hs, gs) = (state(&head, 0.0), state(&graft, 1.0));
        let e = map_state_by_joint_name(&head, &hs, &graft, &gs, &[], &["bowl_joint0"]).unwrap_err().to_string();
        assert!(e.contains("ketchup_joint0"), "{e}");
        let e = map_state_by_joint_name(&head, &hs, &graft, &gs, &["ketchup_joint0"], &[]).unwrap_err().to_string();
        assert!(e.contains("bowl_joint0"), "{e}");
        let e = map_state_by_joint_name(&head, &hs[1..], &graft, &gs, &["ketchup_joint0"], &["bowl_joint0"])
            .unwrap_err()
            .to_string();
        assert!(e.contains("source state has"), "{e}");
        let other = layout(&[("arm", Slide), ("ketchup_joint0", Free)]);
        let e = map_state_by_joint_name(&head, &hs, &other, &state(&other, 0.0), &["ketchup_joint0"], &["bowl_joint0"])
            .unwrap_err()
            .to_string();
        assert!(e.contains("joint arm"), "{e}");
        assert!(free_joint_pose(&head, &hs, "arm").is_err());
        assert!(object_free_joint(&head, "ketchup").is_err());
    }
}
