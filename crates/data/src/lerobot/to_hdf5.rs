//! A LeRobot v3.0 dataset to LIBERO HDF5 files, one `<task>_demo.hdf5` per registry task (as
//! `vla datagen` names them, so `data.root` and the other HDF5 commands find them): each
//! episode one demo, its actions, its state split into our proprio (`ee_states` then
//! `gripper_states`, see `mapping.rs`) and its frames upright.
//!
//! What LeRobot does not keep (MuJoCo states, joint positions, rewards / dones, init state,
//! scene MJCF) is left out, not invented: each demo carries the `sim_state_absent` attribute
//! naming its source episode (format/absent.rs), so training reads the files and the commands
//! that need simulator state (`vla augment`) refuse them by name. Episodes are matched to the
//! registry by their task string as for training (`source.rs`); episodes of tasks that match
//! none are not written and their tasks are listed in the summary.

use std::path::{Path, PathBuf};

use super::dataset::{Camera, Dataset};
use super::error::{LeRobotError, Result};
use super::mapping::Mapping;
use crate::format::{names, AttrValue, DatasetHeader, DatasetWriter, Demo, ImageConvention};
use crate::source::matches_instruction;
use crate::tasks::Task;

/// What a conversion wrote.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct HdfSummary {
    pub out: PathBuf,
    /// (file, demos) per task written.
    pub files: Vec<(PathBuf, usize)>,
    pub frames: usize,
    /// Task strings of the dataset that match no registry task (their episodes are skipped).
    pub unmatched: Vec<String>,
}

fn registry_task(text: &str) -> Option<&'static Task> {
    crate::tasks::all_tasks()
        .find(|t| matches_instruction(text, t.instruction) || matches_instruction(text, t.bddl_language))
}

fn demo_of(d: &Dataset, i: usize) -> Result<Demo> {
    let e = &d.episodes()[i];
    let frames = |cam| (0..e.len).map(|t| d.frame(i, t, cam)).collect::<Result<Vec<_>>>();
    let s = d.states(i);
    let source = format!("converted from the LeRobot dataset {}, episode {}", d.root().display(), e.index);
    Ok(Demo {
        actions: d.actions(i).iter().map(|a| a.map(f64::from)).collect(),
        ee_states: s.iter().map(|r| std::array::from_fn(|j| f64::from(r[j]))).collect(),
        gripper_states: s.iter().map(|r| [f64::from(r[6]), f64::from(r[7])]).collect(),
        agentview: frames(Camera::Agentview)?,
        eye_in_hand: if d.has_wrist() { Some(frames(Camera::Wrist)?) } else { None },
        extra: [(names::SIM_STATE_ABSENT.to_string(), AttrValue::Text(source))].into(),
        ..Demo::default()
    })
}

fn header_of(task: &Task, text: &str) -> DatasetHeader {
    // Only what the dataset says (its task string) and the registry knows (the BDDL path);
    // LIBERO's env name, env args and BDDL text are not in a LeRobot dataset.
    DatasetHeader {
        env_name: String::new(),
        problem_info: DatasetHeader::libero_problem_info("", text),
        bddl_file_name: task.bddl_relpath(),
        bddl_file_content: String::new(),
        env_args: serde_json::Value::Null,
        image_convention: ImageConvention::OpenCv,
    }
}

/// Converts the LeRobot dataset at `root` into a new directory `out` (written as `out.tmp`,
/// then renamed; an existing `out` is refused). `on_demo` gets (done, total) after each demo.
pub fn lerobot_to_hdf5(
    root: &Path,
    out: &Path,
    mapping: &Mapping,
    on_demo: &mut dyn FnMut(usize, usize),
) -> Result<HdfSummary> {
    if out.exists() {
        return Err(LeRobotError::unsupported(out, "already exists (choose a new output directory)"));
    }
    let d = Dataset::open(root, mapping)?;
    let mut by_task: Vec<(&'static Task, String, Vec<usize>)> = Vec::new();
    let mut unmatched: Vec<String> = Vec::new();
    for (i, e) in d.episodes().iter().enumerate() {
        match registry_task(&e.task) {
            Some(t) => match by_task.iter_mut().find(|(k, _, _)| k.id() == t.id()) {
                Some((_, _, v)) => v.push(i),
                None => by_task.push((t, e.task.clone(), vec![i])),
            },
            None if !unmatched.contains(&e.task) => unmatched.push(e.task.clone()),
            None => {}
        }
    }
    if by_task.is_empty() {
        return Err(LeRobotError::unsupported(root, format!("none of its tasks is a registry task: {unmatched:?}")));
    }
    let tmp = PathBuf::from(format!("{}.tmp", out.display()));
    if tmp.exists() {
        return Err(LeRobotError::unsupported(&tmp, "exists (left by an earlier conversion?); remove it first"));
    }
    std::fs::create_dir_all(&tmp).map_err(|e| LeRobotError::io(&tmp, e))?;
    let total: usize = by_task.iter().map(|(_, _, v)| v.len()).sum();
    let (mut done, mut frames, mut files) = (0usize, 0usize, Vec::new());
    for (task, text, episodes) in &by_task {
        let name = format!("{}_demo.hdf5", task.name);
        let path = tmp.join(&name);
        let fail = |e: crate::format::FormatError| LeRobotError::unsupported(&path, e.to_string());
        let mut w = DatasetWriter::create(&path, &header_of(task, text)).map_err(fail)?;
        for &i in episodes {
            let demo = demo_of(&d, i)?;
            frames += demo.len();
            w.add_demo(&demo).map_err(fail)?;
            done += 1;
            on_demo(done, total);
        }
        w.finish().map_err(fail)?;
        files.push((out.join(name), episodes.len()));
    }
    std::fs::rename(&tmp, out).map_err(|e| LeRobotError::io(out, e))?;
    Ok(HdfSummary { out: out.to_path_buf(), files, frames, unmatched })
}
