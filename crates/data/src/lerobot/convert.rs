//! Our LIBERO HDF5 demos (one file per task, `vla datagen` / `vla augment` output or official
//! files) to a LeRobot v3.0 dataset ([`super::writer`]): each demo one episode, its task the
//! file's `language_instruction`, the state our proprio (`ee_states` then `gripper_states`),
//! frames upright as the HDF5 reader returns them.
//!
//! The other direction is [`super::to_hdf5`]: HDF5 files without simulator state (a LeRobot
//! dataset has no MuJoCo states, init states or scene MJCF), which training reads and APA refuses.

use std::path::{Path, PathBuf};

use super::error::{LeRobotError, Result};
use super::writer::{EpisodeIn, Writer};
use crate::format::DatasetReader;

/// What a conversion wrote.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Summary {
    pub out: PathBuf,
    pub episodes: usize,
    pub frames: usize,
    pub tasks: usize,
    pub wrist: bool,
}

/// The `*.hdf5` files of `dir`, sorted by name.
pub fn hdf5_files(dir: &Path) -> Result<Vec<PathBuf>> {
    let rd = std::fs::read_dir(dir).map_err(|e| LeRobotError::io(dir, e))?;
    let mut v: Vec<PathBuf> =
        rd.filter_map(|e| e.ok().map(|e| e.path())).filter(|p| p.extension().is_some_and(|x| x == "hdf5")).collect();
    v.sort();
    if v.is_empty() {
        return Err(LeRobotError::unsupported(dir, "contains no .hdf5 files"));
    }
    Ok(v)
}

fn src(path: &Path, e: impl std::fmt::Display) -> LeRobotError {
    LeRobotError::unsupported(path, e.to_string())
}

/// Converts every demo of `files` into a new dataset at `out`; `on_episode` is called after
/// each episode with (done, total).
pub fn hdf5_to_lerobot(
    files: &[PathBuf],
    out: &Path,
    fps: f64,
    on_episode: &mut dyn FnMut(usize, usize),
) -> Result<Summary> {
    let readers = files
        .iter()
        .map(|p| DatasetReader::open(p).map(|r| (p.clone(), r)).map_err(|e| src(p, e)))
        .collect::<Result<Vec<_>>>()?;
    let total: usize = readers.iter().map(|(_, r)| r.num_demos()).sum();
    let (first_path, first) = readers.first().ok_or_else(|| LeRobotError::unsupported(out, "no input files"))?;
    if first.num_demos() == 0 {
        return Err(src(first_path, "has no demos"));
    }
    let size = first.image_size(0).map_err(|e| src(first_path, e))?;
    let wrist = first.wrist_size(0).map_err(|e| src(first_path, e))?.is_some();
    let mut w = Writer::create(out, fps, size, wrist)?;
    let mut done = 0usize;
    let mut tasks = Vec::new();
    for (path, r) in &readers {
        let task = r
            .header()
            .language_instruction()
            .ok_or_else(|| src(path, "data@problem_info has no language_instruction"))?
            .to_string();
        if !tasks.contains(&task) {
            tasks.push(task.clone());
        }
        for i in 0..r.num_demos() {
            let d = r.read_demo(i).map_err(|e| src(path, e))?;
            let states: Vec<[f32; 8]> = d
                .ee_states
                .iter()
                .zip(&d.gripper_states)
                .map(|(e, g)| [e[0], e[1], e[2], e[3], e[4], e[5], g[0], g[1]].map(|v| v as f32))
                .collect();
            let actions: Vec<[f32; 7]> = d.actions.iter().map(|a| a.map(|v| v as f32)).collect();
            if wrist != d.eye_in_hand.is_some() {
                return Err(src(
                    path,
                    format!(
                        "demo {i}: wrist frames {} but the first demo's {}",
                        if wrist { "absent" } else { "present" },
                        if wrist { "are present" } else { "are absent" }
                    ),
                ));
            }
            w.add_episode(&EpisodeIn {
                task: &task,
                agentview: &d.agentview,
                wrist: d.eye_in_hand.as_deref(),
                states: &states,
                actions: &actions,
            })
            .map_err(|e| src(path, format!("demo {i}: {e}")))?;
            done += 1;
            on_episode(done, total);
        }
    }
    let frames = readers.iter().map(|(_, r)| r.total_frames()).sum();
    let out = w.finish()?;
    Ok(Summary { out, episodes: done, frames, tasks: tasks.len(), wrist })
}
