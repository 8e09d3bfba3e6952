//! `DatasetWriter`: writes one per-task LIBERO-layout file atomically.
//!
//! Everything goes to `<path>.tmp`; `finish()` writes `num_demos` / `total`, closes and
//! fsyncs the file and renames it onto `path`. An existing `path` is untouched until the new
//! file is complete, and a writer dropped without `finish()` (an error mid-way) removes its
//! temporary file. Images are chunked one frame per chunk (`[1,H,W,3]`) and gzip-compressed so
//! a reader decompresses exactly one frame per random access; the small per-step arrays are
//! chunked whole (up to 1024 rows) and gzip-compressed.

use std::path::{Path, PathBuf};

use hdf5::file::FileCloseDegree;
use hdf5::{File, Group};
use ndarray::ArrayView3;

use super::attrs;
use super::error::{FormatError, Result};
use super::h5io::{self, GZIP_LEVEL};
use super::layout::{names, DatasetHeader, Demo, Image, ImageConvention};
use super::reader::DatasetReader;

/// `<path>.tmp` (the suffix is appended to the whole file name).
pub fn tmp_path(path: &Path) -> PathBuf {
    let mut s = path.as_os_str().to_os_string();
    s.push(".tmp");
    PathBuf::from(s)
}

/// Writes a LIBERO-layout file demo by demo; see the module docs for the atomicity contract.
pub struct DatasetWriter {
    path: PathBuf,
    tmp: PathBuf,
    file: Option<File>,
    convention: ImageConvention,
    num_demos: usize,
    total: usize,
    /// (H, W) of agentview and of eye_in_hand (if any) frames, fixed by the first demo.
    image_size: Option<(usize, usize)>,
    wrist_size: Option<Option<(usize, usize)>>,
}

impl DatasetWriter {
    /// Starts `<path>.tmp` (replacing a stale one from a killed run) and writes the header.
    pub fn create(path: impl AsRef<Path>, header: &DatasetHeader) -> Result<Self> {
        let path = path.as_ref().to_path_buf();
        let tmp = tmp_path(&path);
        header.check().map_err(|d| FormatError::invalid_input(&path, names::DATA, d))?;
        let file = File::with_options()
            .with_fapl(|p| p.sec2().fclose_degree(FileCloseDegree::Strong))
            .create(&tmp)
            .map_err(|e| FormatError::hdf5(&tmp, "/", e))?;
        h5io::set_cloexec(&file);
        let w = Self {
            path,
            tmp,
            file: Some(file),
            convention: header.image_convention,
            num_demos: 0,
            total: 0,
            image_size: None,
            wrist_size: None,
        };
        let data = w.file()?.create_group(names::DATA).map_err(|e| FormatError::hdf5(&w.tmp, names::DATA, e))?;
        write_header(&w.tmp, &data, header)?;
        Ok(w)
    }

    /// Final path the file will be renamed to.
    pub fn path(&self) -> &Path {
        &self.path
    }

    pub fn num_demos(&self) -> usize {
        self.num_demos
    }

    /// Frames written so far (sum of T).
    pub fn total_frames(&self) -> usize {
        self.total
    }

    fn file(&self) -> Result<&File> {
        self.file.as_ref().ok_or_else(|| FormatError::invalid_input(&self.path, "/", "writer already finished"))
    }

    fn data(&self) -> Result<Group> {
        self.file()?.group(names::DATA).map_err(|e| FormatError::hdf5(&self.tmp, names::DATA, e))
    }

    /// Refuses frame sizes that differ from the first demo's (set by `commit_sizes`).
    fn check_sizes(&self, obj: &str, image: (usize, usize), wrist: Option<(usize, usize)>) -> Result<()> {
        if let (Some(im), Some(wr)) = (self.image_size, self.wrist_size) {
            if im != image || wr != wrist {
                return Err(FormatError::invalid_input(
                    &self.path,
                    obj,
                    format!(
                        "frame sizes agentview {image:?} / eye_in_hand {wrist:?} differ from the first demo's {im:?} / {wr:?}"
                    ),
                ));
            }
        }
        Ok(())
    }

    /// Records a written demo.
    fn commit(&mut self, len: usize, image: (usize, usize), wrist: Option<(usize, usize)>) -> usize {
        self.image_size.get_or_insert(image);
        self.wrist_size.get_or_insert(wrist);
        self.num_demos += 1;
        self.total += len;
        self.num_demos - 1
    }

    /// Appends `demo` as `data/demo_<n>` and returns n. Frames in `demo` are upright; they are
    /// stored in the header's convention. A refused or failed demo leaves nothing behind and
    /// the writer usable.
    pub fn add_demo(&mut self, demo: &Demo) -> Result<usize> {
        let i = self.num_demos;
        let obj = format!("{}/{}", names::DATA, names::demo(i));
        demo.check().map_err(|d| FormatError::invalid_input(&self.path, &obj, d))?;
        let image = demo.image_size().unwrap_or((0, 0));
        let wrist = demo.eye_in_hand.as_ref().and_then(|w| w.first()).map(|im| (im.h, im.w));
        self.check_sizes(&obj, image, wrist)?;
        let data = self.data()?;
        if let Err(e) = write_demo_group(&self.tmp, &data, &names::demo(i), demo, self.convention) {
            // Drop the partial group so the writer stays usable (the next demo reuses the name).
            if data.link_exists(&names::demo(i)) {
                let _ = data.unlink(&names::demo(i));
            }
            return Err(e);
        }
        Ok(self.commit(demo.len(), image, wrist))
    }

    /// Appends demo `i` of `src`: an HDF5 object copy of its group (no recompression, every
    /// attribute kept) when `src` stores frames in this writer's convention, otherwise read
    /// upright and rewritten in it.
    pub(crate) fn add_demo_from(&mut self, src: &DatasetReader, i: usize) -> Result<usize> {
        if src.header().image_convention == self.convention {
            self.add_demo_copy(src.demo_group(i)?, src.demo_len(i)?, src.image_size(i)?, src.wrist_size(i)?)
        } else {
            self.add_demo(&src.read_demo(i)?)
        }
    }

    /// Appends a demo group copied verbatim (HDF5 object copy: no decompression) from another
    /// file whose frames are in this writer's convention. The caller has checked the group.
    fn add_demo_copy(
        &mut self,
        src: &Group,
        len: usize,
        image: (usize, usize),
        wrist: Option<(usize, usize)>,
    ) -> Result<usize> {
        let i = self.num_demos;
        let obj = format!("{}/{}", names::DATA, names::demo(i));
        self.check_sizes(&obj, image, wrist)?;
        let data = self.data()?;
        src.copy_to(&data, &names::demo(i)).map_err(|e| FormatError::hdf5(&self.tmp, &obj, e))?;
        Ok(self.commit(len, image, wrist))
    }

    /// Image convention frames are stored in.
    pub fn convention(&self) -> ImageConvention {
        self.convention
    }

    /// Writes the counts, closes and fsyncs the file and renames it onto `path`.
    pub fn finish(mut self) -> Result<PathBuf> {
        let data = self.data()?;
        attrs::write_int_attr(&self.tmp, &data, names::DATA, names::NUM_DEMOS, self.num_demos as i64)?;
        attrs::write_int_attr(&self.tmp, &data, names::DATA, names::TOTAL, self.total as i64)?;
        drop(data);
        if let Some(f) = self.file.take() {
            f.close().map_err(|e| FormatError::hdf5(&self.tmp, "/", e))?;
        }
        publish(&self.tmp, &self.path)?;
        tracing::debug!(path = %self.path.display(), demos = self.num_demos, frames = self.total, "wrote dataset");
        Ok(self.path.clone())
    }
}

impl Drop for DatasetWriter {
    fn drop(&mut self) {
        // Not finished: close and remove the partial temporary file.
        if let Some(f) = self.file.take() {
            let _ = f.close();
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

/// fsyncs `tmp`, renames it onto `path`, fsyncs the directory (best effort on the last).
pub(crate) fn publish(tmp: &Path, path: &Path) -> Result<()> {
    std::fs::File::open(tmp).and_then(|f| f.sync_all()).map_err(|e| FormatError::io(tmp, e))?;
    std::fs::rename(tmp, path).map_err(|e| FormatError::io(path, e))?;
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        if let Ok(d) = std::fs::File::open(dir) {
            let _ = d.sync_all();
        }
    }
    Ok(())
}

/// The attributes of group `data`, except the counts written by `finish()`.
pub(crate) fn write_header(path: &Path, data: &Group, h: &DatasetHeader) -> Result<()> {
    let g = names::DATA;
    attrs::write_str_attr(path, data, g, names::ENV_NAME, &h.env_name)?;
    attrs::write_str_attr(path, data, g, names::PROBLEM_INFO, &h.problem_info.to_string())?;
    attrs::write_str_attr(path, data, g, names::BDDL_FILE_NAME, &h.bddl_file_name)?;
    attrs::write_str_attr(path, data, g, names::BDDL_FILE_CONTENT, &h.bddl_file_content)?;
    attrs::write_str_attr(path, data, g, names::ENV_ARGS, &h.env_args.to_string())?;
    attrs::write_str_attr(path, data, g, names::IMAGE_CONVENTION, h.image_convention.as_str())
}

/// Writes `demo` (already checked) as group `data/<name>`.
pub(crate) fn write_demo_group(
    path: &Path,
    data: &Group,
    name: &str,
    demo: &Demo,
    conv: ImageConvention,
) -> Result<()> {
    let gname = format!("{}/{name}", names::DATA);
    let g = data.create_group(name).map_err(|e| FormatError::hdf5(path, &gname, e))?;
    let obs = g.create_group(names::OBS).map_err(|e| FormatError::hdf5(path, &format!("{gname}/obs"), e))?;
    let t = demo.len();
    let o = |n: &str| format!("{gname}/{n}");

    let flat = |rows: &[&[f64]]| rows.iter().flat_map(|r| r.iter().copied()).collect::<Vec<f64>>();
    // A demo without simulator state (format/absent.rs) leaves those fields out.
    let sim = !demo.extra.contains_key(names::SIM_STATE_ABSENT);
    let actions: Vec<&[f64]> = demo.actions.iter().map(|r| &r[..]).collect();
    h5io::write_matrix(path, &g, names::ACTIONS, &o(names::ACTIONS), t, 7, &flat(&actions))?;
    let leaf = |n: &'static str| n.trim_start_matches("obs/");
    if sim {
        let states: Vec<&[f64]> = demo.states.iter().map(|r| &r[..]).collect();
        h5io::write_matrix(path, &g, names::STATES, &o(names::STATES), t, demo.state_dim(), &flat(&states))?;
        let robot: Vec<&[f64]> = demo.robot_states.iter().map(|r| &r[..]).collect();
        h5io::write_matrix(path, &g, names::ROBOT_STATES, &o(names::ROBOT_STATES), t, 9, &flat(&robot))?;
        h5io::write_u8_vec(path, &g, names::REWARDS, &o(names::REWARDS), &demo.rewards)?;
        h5io::write_u8_vec(path, &g, names::DONES, &o(names::DONES), &demo.dones)?;
        let joints: Vec<&[f64]> = demo.joint_states.iter().map(|r| &r[..]).collect();
        h5io::write_matrix(path, &obs, leaf(names::JOINT_STATES), &o(names::JOINT_STATES), t, 7, &flat(&joints))?;
    }
    let gripper: Vec<&[f64]> = demo.gripper_states.iter().map(|r| &r[..]).collect();
    h5io::write_matrix(path, &obs, leaf(names::GRIPPER_STATES), &o(names::GRIPPER_STATES), t, 2, &flat(&gripper))?;
    let ee: Vec<&[f64]> = demo.ee_states.iter().map(|r| &r[..]).collect();
    h5io::write_matrix(path, &obs, leaf(names::EE_STATES), &o(names::EE_STATES), t, 6, &flat(&ee))?;
    let pos: Vec<&[f64]> = demo.ee_states.iter().map(|r| &r[..3]).collect();
    h5io::write_matrix(path, &obs, leaf(names::EE_POS), &o(names::EE_POS), t, 3, &flat(&pos))?;
    let ori: Vec<&[f64]> = demo.ee_states.iter().map(|r| &r[3..]).collect();
    h5io::write_matrix(path, &obs, leaf(names::EE_ORI), &o(names::EE_ORI), t, 3, &flat(&ori))?;

    write_frames(path, &obs, leaf(names::AGENTVIEW), &o(names::AGENTVIEW), &demo.agentview, conv)?;
    if let Some(w) = &demo.eye_in_hand {
        write_frames(path, &obs, leaf(names::EYE_IN_HAND), &o(names::EYE_IN_HAND), w, conv)?;
    }

    attrs::write_int_attr(path, &g, &gname, names::NUM_SAMPLES, t as i64)?;
    if sim {
        attrs::write_f64s_attr(path, &g, &gname, names::INIT_STATE, &demo.init_state)?;
        attrs::write_str_attr(path, &g, &gname, names::MODEL_FILE, &demo.model_file)?;
    }
    for (k, v) in &demo.extra {
        attrs::write_attr_value(path, &g, &gname, k, v)?;
    }
    Ok(())
}

/// `[T,H,W,3]` u8, one gzip chunk per frame, converted from upright to `conv`.
fn write_frames(path: &Path, g: &Group, name: &str, obj: &str, frames: &[Image], conv: ImageConvention) -> Result<()> {
    let (h, w) = frames.first().map_or((0, 0), |f| (f.h, f.w));
    let h5 = |e: hdf5::Error| FormatError::hdf5(path, obj, e);
    let ds = g
        .new_dataset::<u8>()
        .shape([frames.len(), h, w, 3])
        .chunk([1, h, w, 3])
        .deflate(GZIP_LEVEL)
        .create(name)
        .map_err(h5)?;
    let mut scratch = Image::zeros(h, w);
    for (t, frame) in frames.iter().enumerate() {
        let bytes: &[u8] = if conv == ImageConvention::OpenCv {
            &frame.data
        } else {
            scratch.data.copy_from_slice(&frame.data);
            conv.from_upright(&mut scratch);
            &scratch.data
        };
        let view = ArrayView3::from_shape((h, w, 3), bytes)
            .map_err(|e| FormatError::invalid_input(path, obj, e.to_string()))?;
        ds.write_slice(view, (t, .., .., ..)).map_err(h5)?;
    }
    Ok(())
}
