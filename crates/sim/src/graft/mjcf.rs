//! Body poses from a stored MJCF model. LIBERO samples fixture poses (cabinet, stove, rack) into
//! the model's `body_pos` / `body_quat` at every reset; they are not in the flattened state, so a
//! demo's scene can only be rebuilt with them from the `model_file` it stores. MuJoCo's saver
//! (`mj_saveLastXML`, behind `sim.model.get_xml()`) writes the current model values, so the
//! fixture placement of the recorded episode is in that text.
use super::{GraftError, GraftResult};
use crate::obs::Pose;

fn attr<'a>(tag: &'a str, key: &str) -> Option<&'a str> {
    let pat = format!(" {key}=\"");
    let s = tag.find(&pat)? + pat.len();
    let e = tag[s..].find('"')? + s;
    Some(&tag[s..e])
}

fn floats<const N: usize>(v: &str, what: &str) -> GraftResult<[f64; N]> {
    let xs: Vec<f64> = v
        .split_whitespace()
        .map(str::parse)
        .collect::<Result<_, _>>()
        .map_err(|_| GraftError::Mjcf(format!("{what}: cannot read '{v}'")))?;
    xs.try_into().map_err(|_| GraftError::Mjcf(format!("{what}: expected {N} numbers in '{v}'")))
}

/// The pose (relative to the parent body) of body `name` as the MJCF text states it. Defaults:
/// position 0, identity quaternion (wxyz). Orientations written as euler / axisangle / xyaxes /
/// zaxis are refused (MuJoCo's saver always writes quat).
pub fn body_pose_in_mjcf(xml: &str, name: &str) -> GraftResult<Pose> {
    let needle = format!(" name=\"{name}\"");
    let mut from = 0;
    while let Some(off) = xml[from..].find("<body") {
        let s = from + off;
        let e = xml[s..].find('>').map(|e| s + e).ok_or_else(|| GraftError::Mjcf("unterminated <body> tag".into()))?;
        let tag = &xml[s..e];
        from = e;
        if !tag[5..].starts_with(char::is_whitespace) || !tag.contains(&needle) {
            continue;
        }
        if let Some(other) = ["euler", "axisangle", "xyaxes", "zaxis"].into_iter().find(|k| attr(tag, k).is_some()) {
            return Err(GraftError::Mjcf(format!(
                "body {name}: orientation given as '{other}'; only quat is supported"
            )));
        }
        let pos =
            attr(tag, "pos").map(|v| floats::<3>(v, &format!("body {name} pos"))).transpose()?.unwrap_or([0.0; 3]);
        let quat = attr(tag, "quat")
            .map(|v| floats::<4>(v, &format!("body {name} quat")))
            .transpose()?
            .unwrap_or([1.0, 0.0, 0.0, 0.0]);
        return Ok(Pose { pos, quat_wxyz: quat });
    }
    Err(GraftError::Mjcf(format!("no <body name=\"{name}\"> in the model")))
}

#[cfg(test)]
mod tests {
    use super::*;

    const XML: &str = r#"<mujoco model="base">
  <worldbody>
    <body name="wooden_cabinet_1_main" pos="0.0356063 -0.273873 0.905" quat="0.231028 0 0 0.972947">
      <body name="wooden_cabinet_1_main_top" pos="0 0 0.1"/>
    </body>
    <body name="flat_stove_1_main" pos="-0.412241 -0.131272 0.905">
    </body>
    <bodyx name="odd"/>
    <body name="tilted" euler="0 0 1"/>
    <body name="bad" pos="1 2"/>
  </worldbody>
</mujoco>"#;

    #[test]
    fn reads_saved_fixture_poses() {
        let p = body_pose_in_mjcf(XML, "wooden_cabinet_1_main").unwrap();
        assert_eq!(p.pos, [0.0356063, -0.273873, 0.905]);
        assert_eq!(p.quat_wxyz, [0.231028, 0.0, 0.0, 0.972947]);
        let p = body_pose_in_mjcf(XML, "flat_stove_1_main").unwrap();
        assert_eq!(p.quat_wxyz, [1.0, 0.0, 0.0, 0.0]);
        // The exact name, not a prefix of a child's name.
        assert_eq!(body_pose_in_mjcf(XML, "wooden_cabinet_1_main_top").unwrap().pos, [0.0, 0.0, 0.1]);
    }

    #[test]
    fn refuses_what_it_cannot_read() {
        assert!(body_pose_in_mjcf(XML, "odd").unwrap_err().to_string().contains("no <body"));
        assert!(body_pose_in_mjcf(XML, "tilted").unwrap_err().to_string().contains("euler"));
        assert!(body_pose_in_mjcf(XML, "bad").unwrap_err().to_string().contains("expected 3"));
        assert!(body_pose_in_mjcf(XML, "missing").is_err());
    }
}
