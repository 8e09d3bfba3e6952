//! `DatasetReader`: random access into one LIBERO-layout file.
//!
//! `open` parses the header and checks, for every demo, the datasets that random access
//! serves (`actions`, `obs/agentview_rgb`, `obs/eye_in_hand_rgb`); the other datasets are
//! checked when read. Demos are listed in numeric order (`demo_2` before `demo_10`).
//! `frame` (agentview) and `wrist_frame` (eye-in-hand) read one frame only and return it upright
//! whatever the file's convention.
//!
//! Threads: the reader is `Send + Sync` (HDF5 handles are plain ids). hdf5-metno serialises
//! every HDF5 call behind one process-wide reentrant mutex, so `frame` avoids libhdf5 where it
//! can: on a demo's first frame read it looks up where that dataset's frames are stored
//! (`direct.rs`) and from then on reads and inflates frames itself, so loader threads decode in
//! parallel. Layouts `direct.rs` does not serve are read through an HDF5 hyperslab selection.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use hdf5::types::TypeDescriptor;
use hdf5::{Dataset, File, Group};
use ndarray::Ix3;
use serde_json::Value;

use super::attrs;
use super::direct::FrameIndex;
use super::error::{FormatError, Result};
use super::h5io;
use super::layout::{names, AttrValue, DatasetHeader, Demo, Image, ImageConvention};
use super::schema::{self, Spec};

/// Proprioception of one demo, as f32 for the model.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Proprio {
    /// eef pos (3) + axis-angle (3).
    pub ee_states: Vec<[f32; 6]>,
    pub gripper_states: Vec<[f32; 2]>,
    pub joint_states: Vec<[f32; 7]>,
}

struct DemoEntry {
    name: String,
    group: Group,
    len: usize,
    agentview: Dataset,
    image: (usize, usize),
    wrist: Option<(Dataset, (usize, usize))>,
    /// Storage of the agentview frames, looked up on the first frame read (`None` inside: read
    /// through HDF5).
    direct: OnceLock<Option<FrameIndex>>,
    /// The same for the eye-in-hand frames.
    wrist_direct: OnceLock<Option<FrameIndex>>,
}

/// Read access to one file; see the module docs.
pub struct DatasetReader {
    path: PathBuf,
    _file: File,
    /// The same file opened for plain reads (`direct.rs`); `None` when the file starts with a
    /// user block, whose offset HDF5's addresses would not include.
    raw: Option<std::fs::File>,
    header: DatasetHeader,
    demos: Vec<DemoEntry>,
}

/// Parses the attributes of group `data` into a header.
pub(crate) fn read_header(path: &Path, data: &Group) -> Result<DatasetHeader> {
    let g = names::DATA;
    let s = |name: &str| attrs::read_str_attr(path, data, g, name);
    let json = |name: &str| -> Result<Value> {
        let text = s(name)?;
        serde_json::from_str(&text)
            .map_err(|e| FormatError::bad_value(path, &attrs::attr_obj(g, name), format!("not valid JSON: {e}")))
    };
    let problem_info = json(names::PROBLEM_INFO)?;
    let conv_text = s(names::IMAGE_CONVENTION)?;
    let image_convention = ImageConvention::parse(&conv_text).ok_or_else(|| {
        FormatError::bad_value(
            path,
            &attrs::attr_obj(g, names::IMAGE_CONVENTION),
            format!("expected 'opengl' or 'opencv', found '{conv_text}'"),
        )
    })?;
    let header = DatasetHeader {
        env_name: s(names::ENV_NAME)?,
        problem_info,
        bddl_file_name: s(names::BDDL_FILE_NAME)?,
        bddl_file_content: s(names::BDDL_FILE_CONTENT)?,
        env_args: json(names::ENV_ARGS)?,
        image_convention,
    };
    header.check().map_err(|d| FormatError::bad_value(path, &attrs::attr_obj(g, names::PROBLEM_INFO), d))?;
    Ok(header)
}

/// `demo_<i>` members of `data`, sorted by i. Other members are ignored.
pub(crate) fn demo_names(path: &Path, data: &Group) -> Result<Vec<String>> {
    let members = data.member_names().map_err(|e| FormatError::hdf5(path, names::DATA, e))?;
    let mut demos: Vec<(u64, String)> =
        members.into_iter().filter_map(|m| names::parse_demo(&m).map(|i| (i, m))).collect();
    demos.sort();
    Ok(demos.into_iter().map(|(_, m)| m).collect())
}

fn hw(shape: &[usize]) -> (usize, usize) {
    (shape[1], shape[2])
}

impl DatasetReader {
    /// Opens `path` read-only; see the module docs for what is checked here.
    pub fn open(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref().to_path_buf();
        let file = h5io::open_file(&path)?;
        let data = h5io::group(&path, &file, names::DATA, names::DATA)?;
        let header = read_header(&path, &data)?;
        let mut demos = Vec::new();
        for name in demo_names(&path, &data)? {
            let gname = format!("{}/{name}", names::DATA);
            let group = h5io::group(&path, &data, &name, &gname)?;
            let actions = schema::required(&path, &group, &gname, &schema::ACTIONS, None)?;
            let len = actions.shape[0];
            if len == 0 {
                return Err(FormatError::inconsistent(&path, &actions.obj, "demo has no steps (T = 0)"));
            }
            let av = schema::required(&path, &group, &gname, &schema::AGENTVIEW, Some(len))?;
            let wrist = schema::check(&path, &group, &gname, &schema::EYE_IN_HAND, Some(len))?.map(|c| {
                let s = hw(&c.shape);
                (c.ds, s)
            });
            demos.push(DemoEntry {
                name,
                group,
                len,
                image: hw(&av.shape),
                agentview: av.ds,
                wrist,
                direct: OnceLock::new(),
                wrist_direct: OnceLock::new(),
            });
        }
        let raw = if file.userblock() == 0 {
            Some(std::fs::File::open(&path).map_err(|e| FormatError::io(&path, e))?)
        } else {
            None
        };
        Ok(Self { path, _file: file, raw, header, demos })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    pub fn header(&self) -> &DatasetHeader {
        &self.header
    }

    /// Number of `demo_<i>` groups (not the `num_demos` attribute; `validate` compares them).
    pub fn num_demos(&self) -> usize {
        self.demos.len()
    }

    /// Group names in numeric order: `demo_0, demo_1, ..., demo_10`.
    pub fn demo_names(&self) -> Vec<&str> {
        self.demos.iter().map(|d| d.name.as_str()).collect()
    }

    fn entry(&self, i: usize) -> Result<&DemoEntry> {
        self.demos.get(i).ok_or(FormatError::OutOfRange {
            path: self.path.as_path().into(),
            object: names::DATA.into(),
            index: i,
            len: self.demos.len(),
        })
    }

    fn gname(&self, i: usize) -> Result<String> {
        Ok(format!("{}/{}", names::DATA, self.entry(i)?.name))
    }

    /// Steps T of demo `i` (the i-th in numeric order).
    pub fn demo_len(&self, i: usize) -> Result<usize> {
        Ok(self.entry(i)?.len)
    }

    /// Sum of T over all demos.
    pub fn total_frames(&self) -> usize {
        self.demos.iter().map(|d| d.len).sum()
    }

    /// (H, W) of demo `i`'s agentview frames.
    pub fn image_size(&self, i: usize) -> Result<(usize, usize)> {
        Ok(self.entry(i)?.image)
    }

    /// (H, W) of demo `i`'s eye-in-hand frames, if it has them.
    pub fn wrist_size(&self, i: usize) -> Result<Option<(usize, usize)>> {
        Ok(self.entry(i)?.wrist.as_ref().map(|w| w.1))
    }

    fn checked(&self, i: usize, spec: &Spec) -> Result<schema::Checked> {
        let e = self.entry(i)?;
        schema::required(&self.path, &e.group, &self.gname(i)?, spec, Some(e.len))
    }

    fn float_rows<const N: usize>(&self, i: usize, spec: &Spec) -> Result<Vec<[f32; N]>> {
        let c = self.checked(i, spec)?;
        Ok(h5io::rows(&h5io::read_all::<f32>(&self.path, &c.ds, &c.obj)?))
    }

    fn float_rows_f64<const N: usize>(&self, i: usize, spec: &Spec) -> Result<Vec<[f64; N]>> {
        let c = self.checked(i, spec)?;
        Ok(h5io::rows(&h5io::read_all::<f64>(&self.path, &c.ds, &c.obj)?))
    }

    /// Actions of demo `i` as f32 rows.
    pub fn actions(&self, i: usize) -> Result<Vec<[f32; 7]>> {
        self.float_rows(i, &schema::ACTIONS)
    }

    /// Frame `t` of dataset `ds` (`leaf` under demo `i`), upright: through `direct` when given,
    /// else through an HDF5 hyperslab selection.
    fn read_frame(
        &self,
        i: usize,
        t: usize,
        ds: &Dataset,
        size: (usize, usize),
        leaf: &str,
        direct: Option<(&FrameIndex, &std::fs::File)>,
    ) -> Result<Image> {
        let e = self.entry(i)?;
        let obj = format!("{}/{leaf}", self.gname(i)?);
        if t >= e.len {
            return Err(FormatError::OutOfRange {
                path: self.path.as_path().into(),
                object: obj,
                index: t,
                len: e.len,
            });
        }
        let data = match direct {
            Some((index, raw)) => index.read(raw, t, &self.path, &obj)?,
            None => {
                let arr = ds
                    .read_slice::<u8, _, Ix3>((t, .., .., ..))
                    .map_err(|err| FormatError::hdf5(&self.path, &obj, err))?;
                if arr.is_standard_layout() {
                    arr.into_raw_vec_and_offset().0
                } else {
                    arr.iter().copied().collect()
                }
            }
        };
        let mut img = Image { h: size.0, w: size.1, data };
        self.header.image_convention.to_upright(&mut img);
        Ok(img)
    }

    /// Where demo `e`'s agentview frames lie, looked up once, with the file to read them from;
    /// `None` when they are read through HDF5.
    fn direct_index<'a>(&'a self, e: &'a DemoEntry) -> Option<(&'a FrameIndex, &'a std::fs::File)> {
        let raw = self.raw.as_ref()?;
        e.direct
            .get_or_init(|| FrameIndex::build(&e.agentview, e.len, e.image.0 * e.image.1 * 3))
            .as_ref()
            .map(|i| (i, raw))
    }

    /// The same for demo `e`'s eye-in-hand frames (`None` also when it has none).
    fn wrist_direct_index<'a>(&'a self, e: &'a DemoEntry) -> Option<(&'a FrameIndex, &'a std::fs::File)> {
        let raw = self.raw.as_ref()?;
        let (ds, (h, w)) = e.wrist.as_ref()?;
        e.wrist_direct.get_or_init(|| FrameIndex::build(ds, e.len, h * w * 3)).as_ref().map(|i| (i, raw))
    }

    /// Agentview frame `t` of demo `i`, upright. Reads only that frame, outside libhdf5 when the
    /// storage layout allows (see the module docs).
    pub fn frame(&self, i: usize, t: usize) -> Result<Image> {
        let e = self.entry(i)?;
        self.read_frame(i, t, &e.agentview, e.image, names::AGENTVIEW, self.direct_index(e))
    }

    /// How `frame` reads demo `i`'s agentview frames: "contiguous", "deflate-chunks" or
    /// "raw-chunks" (bypassing libhdf5), or "hdf5".
    pub fn frame_access(&self, i: usize) -> Result<&'static str> {
        Ok(self.direct_index(self.entry(i)?).map_or("hdf5", |(index, _)| index.kind()))
    }

    /// Eye-in-hand frame `t` of demo `i`, upright; `None` when the demo has no wrist camera.
    /// Read like `frame` (outside libhdf5 where the layout allows).
    pub fn wrist_frame(&self, i: usize, t: usize) -> Result<Option<Image>> {
        let e = self.entry(i)?;
        match &e.wrist {
            Some((ds, size)) => {
                self.read_frame(i, t, ds, *size, names::EYE_IN_HAND, self.wrist_direct_index(e)).map(Some)
            }
            None => Ok(None),
        }
    }

    /// ee_states / gripper_states / joint_states of demo `i` as f32.
    /// (`joint_states` is empty for a demo without simulator state, format/absent.rs.)
    pub fn proprio(&self, i: usize) -> Result<Proprio> {
        let joint_states = match self.sim_state_absent(i)? {
            None => self.float_rows(i, &schema::JOINT_STATES)?,
            Some(_) => Vec::new(),
        };
        Ok(Proprio {
            ee_states: self.float_rows(i, &schema::EE_STATES)?,
            gripper_states: self.float_rows(i, &schema::GRIPPER_STATES)?,
            joint_states,
        })
    }

    /// `init_state` attribute of demo `i` (flattened MuJoCo state at t=0).
    pub fn init_state(&self, i: usize) -> Result<Vec<f64>> {
        self.require_sim_state(i, names::INIT_STATE)?;
        let e = self.entry(i)?;
        attrs::read_f64s_attr(&self.path, &e.group, &self.gname(i)?, names::INIT_STATE)
    }

    /// `model_file` attribute of demo `i` (MJCF xml).
    pub fn model_file(&self, i: usize) -> Result<String> {
        self.require_sim_state(i, names::MODEL_FILE)?;
        let e = self.entry(i)?;
        attrs::read_str_attr(&self.path, &e.group, &self.gname(i)?, names::MODEL_FILE)
    }

    /// States `[T,D]` of demo `i`, one Vec per step.
    pub fn states(&self, i: usize) -> Result<Vec<Vec<f64>>> {
        self.require_sim_state(i, names::STATES)?;
        let c = self.checked(i, &schema::STATES)?;
        let flat = h5io::read_all::<f64>(&self.path, &c.ds, &c.obj)?;
        Ok(flat.chunks_exact(c.shape[1]).map(<[f64]>::to_vec).collect())
    }

    /// Demo-group attributes other than the official ones (`source_seed`, ...). Attributes of
    /// types we do not represent (compound, references) are skipped.
    pub fn demo_extra(&self, i: usize) -> Result<BTreeMap<String, AttrValue>> {
        let e = self.entry(i)?;
        let gname = self.gname(i)?;
        let attr_names = e.group.attr_names().map_err(|err| FormatError::hdf5(&self.path, &gname, err))?;
        let mut out = BTreeMap::new();
        for name in attr_names {
            if names::DEMO_ATTRS.contains(&name.as_str()) {
                continue;
            }
            match attrs::read_attr_value(&self.path, &e.group, &gname, &name)? {
                Some(v) => {
                    out.insert(name, v);
                }
                None => tracing::debug!(attr = %name, group = %gname, "skipping attribute of unsupported type"),
            }
        }
        Ok(out)
    }

    fn flags(&self, i: usize, spec: &Spec) -> Result<Vec<u8>> {
        let c = self.checked(i, spec)?;
        let t = h5io::dataset_type(&self.path, &c.ds, &c.obj)?;
        if t == TypeDescriptor::Boolean {
            let b = h5io::read_all::<bool>(&self.path, &c.ds, &c.obj)?;
            return Ok(b.into_iter().map(u8::from).collect());
        }
        h5io::read_all::<u8>(&self.path, &c.ds, &c.obj)
    }

    fn all_frames(&self, i: usize, spec: &Spec) -> Result<Vec<Image>> {
        let c = self.checked(i, spec)?;
        let (h, w) = hw(&c.shape);
        let flat = h5io::read_all::<u8>(&self.path, &c.ds, &c.obj)?;
        Ok(flat
            .chunks_exact(h * w * 3)
            .map(|f| {
                let mut img = Image { h, w, data: f.to_vec() };
                self.header.image_convention.to_upright(&mut img);
                img
            })
            .collect())
    }

    /// Everything of demo `i`, frames upright. Loads the whole demo (without the fields a demo
    /// without simulator state leaves out).
    pub fn read_demo(&self, i: usize) -> Result<Demo> {
        if self.sim_state_absent(i)?.is_some() {
            return self.read_demo_without_sim_state(i);
        }
        let e = self.entry(i)?;
        let eye_in_hand = match e.wrist {
            Some(_) => Some(self.all_frames(i, &schema::EYE_IN_HAND)?),
            None => None,
        };
        Ok(Demo {
            actions: self.float_rows_f64(i, &schema::ACTIONS)?,
            states: self.states(i)?,
            robot_states: self.float_rows_f64(i, &schema::ROBOT_STATES)?,
            rewards: self.flags(i, &schema::REWARDS)?,
            dones: self.flags(i, &schema::DONES)?,
            agentview: self.all_frames(i, &schema::AGENTVIEW)?,
            eye_in_hand,
            gripper_states: self.float_rows_f64(i, &schema::GRIPPER_STATES)?,
            joint_states: self.float_rows_f64(i, &schema::JOINT_STATES)?,
            ee_states: self.float_rows_f64(i, &schema::EE_STATES)?,
            init_state: self.init_state(i)?,
            model_file: self.model_file(i)?,
            extra: self.demo_extra(i)?,
        })
    }

    fn read_demo_without_sim_state(&self, i: usize) -> Result<Demo> {
        let eye_in_hand = match self.entry(i)?.wrist {
            Some(_) => Some(self.all_frames(i, &schema::EYE_IN_HAND)?),
            None => None,
        };
        Ok(Demo {
            actions: self.float_rows_f64(i, &schema::ACTIONS)?,
            agentview: self.all_frames(i, &schema::AGENTVIEW)?,
            eye_in_hand,
            gripper_states: self.float_rows_f64(i, &schema::GRIPPER_STATES)?,
            ee_states: self.float_rows_f64(i, &schema::EE_STATES)?,
            extra: self.demo_extra(i)?,
            ..Demo::default()
        })
    }

    /// The HDF5 group of demo `i` (for object copies in `merge_parts`).
    pub(crate) fn demo_group(&self, i: usize) -> Result<&Group> {
        Ok(&self.entry(i)?.group)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reader_is_send_and_sync() {
        fn check<T: Send + Sync>() {}
        check::<DatasetReader>();
    }
}
