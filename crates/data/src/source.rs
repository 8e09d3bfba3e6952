//! Where a training set's demos come from: a LIBERO HDF5 file per task (ours or official), or
//! one task's episodes of a LeRobot v3.0 dataset. `data.root` decides: a directory with
//! `meta/info.json` is a LeRobot dataset ([`crate::lerobot`]), anything else holds HDF5 files.
//! The loader reads frames through this type and never needs to know which it is.

use std::path::{Path, PathBuf};
#[cfg(feature = "lerobot")]
use std::sync::Arc;

use crate::error::{DataError, Result};
use crate::format::{DatasetReader, Image};
#[cfg(feature = "lerobot")]
use crate::lerobot::{Camera, Dataset};

/// The demos of one task (or one augmented-demo file).
pub enum DemoSource {
    Hdf5(DatasetReader),
    /// Episodes of a LeRobot dataset (built with the `lerobot` feature only) (positions in [`Dataset::episodes`]); demo `i` of this
    /// source is episode `episodes[i]`.
    #[cfg(feature = "lerobot")]
    LeRobot {
        dataset: Arc<Dataset>,
        episodes: Vec<usize>,
    },
}

fn stream(path: &Path, e: impl std::fmt::Display) -> DataError {
    DataError::Stream { reason: format!("{}: {e}", path.display()) }
}

#[cfg(feature = "lerobot")]
fn lr(e: crate::lerobot::LeRobotError) -> DataError {
    DataError::Stream { reason: e.to_string() }
}

impl DemoSource {
    #[cfg(feature = "lerobot")]
    fn episode(&self, i: usize, path: &Path) -> Result<(&Arc<Dataset>, usize)> {
        match self {
            Self::LeRobot { dataset, episodes } => {
                episodes.get(i).map(|&e| (dataset, e)).ok_or_else(|| stream(path, format!("no demo {i}")))
            }
            Self::Hdf5(_) => Err(stream(path, "not a LeRobot source")),
        }
    }

    /// Demo names in this source's order (`demo_<i>` for HDF5, `episode_<index>` for LeRobot).
    pub fn demo_names(&self) -> Vec<String> {
        match self {
            Self::Hdf5(r) => r.demo_names().iter().map(|s| s.to_string()).collect(),
            #[cfg(feature = "lerobot")]
            Self::LeRobot { dataset, episodes } => {
                episodes.iter().map(|&e| format!("episode_{}", dataset.episodes()[e].index)).collect()
            }
        }
    }

    /// Agentview frame `t` of demo `i`, upright.
    pub fn frame(&self, path: &Path, i: usize, t: usize) -> Result<Image> {
        match self {
            Self::Hdf5(r) => r.frame(i, t).map_err(|e| stream(path, e)),
            #[cfg(feature = "lerobot")]
            Self::LeRobot { .. } => {
                let (d, e) = self.episode(i, path)?;
                d.frame(e, t, Camera::Agentview).map_err(lr)
            }
        }
    }

    /// Wrist frame `t` of demo `i`, upright; `None` without a wrist camera.
    pub fn wrist_frame(&self, path: &Path, i: usize, t: usize) -> Result<Option<Image>> {
        match self {
            Self::Hdf5(r) => r.wrist_frame(i, t).map_err(|e| stream(path, e)),
            #[cfg(feature = "lerobot")]
            Self::LeRobot { .. } => {
                let (d, e) = self.episode(i, path)?;
                if !d.has_wrist() {
                    return Ok(None);
                }
                d.frame(e, t, Camera::Wrist).map(Some).map_err(lr)
            }
        }
    }

    /// (H, W) of demo `i`'s agentview frames.
    pub fn image_size(&self, path: &Path, i: usize) -> Result<(usize, usize)> {
        match self {
            Self::Hdf5(r) => r.image_size(i).map_err(|e| stream(path, e)),
            #[cfg(feature = "lerobot")]
            Self::LeRobot { dataset, .. } => dataset.frame_size(Camera::Agentview).map_err(lr),
        }
    }

    /// Whether demo `i` has wrist frames.
    pub fn has_wrist(&self, path: &Path, i: usize) -> Result<bool> {
        match self {
            Self::Hdf5(r) => Ok(r.wrist_size(i).map_err(|e| stream(path, e))?.is_some()),
            #[cfg(feature = "lerobot")]
            Self::LeRobot { dataset, .. } => Ok(dataset.has_wrist()),
        }
    }

    /// The dataset path a missing-wrist message names for demo `i`.
    pub fn wrist_location(&self, i: usize) -> String {
        match self {
            Self::Hdf5(r) => format!(
                "{}/{}/{}",
                crate::format::names::DATA,
                r.demo_names().get(i).copied().unwrap_or("?"),
                crate::format::names::EYE_IN_HAND
            ),
            #[cfg(feature = "lerobot")]
            Self::LeRobot { .. } => "the wrist camera feature (data.lerobot.wrist)".into(),
        }
    }

    /// The HDF5 reader, for code that needs HDF5-only data (states, init states).
    pub fn hdf5(&self) -> Option<&DatasetReader> {
        match self {
            Self::Hdf5(r) => Some(r),
            #[cfg(feature = "lerobot")]
            Self::LeRobot { .. } => None,
        }
    }
}

/// A task's demos in a LeRobot dataset: the episodes whose task string is the task's instruction
/// (compared after lower-casing, trimming and dropping a final period, as LIBERO's language
/// reads). Pure over the dataset's task strings.
pub fn matches_instruction(lerobot_task: &str, instruction: &str) -> bool {
    let norm =
        |s: &str| s.trim().trim_end_matches('.').trim().to_lowercase().split_whitespace().collect::<Vec<_>>().join(" ");
    norm(lerobot_task) == norm(instruction)
}

/// The path a LeRobot source is reported under (the dataset root with the task).
pub fn lerobot_label(root: &Path, task_id: &str) -> PathBuf {
    root.join(format!("#{task_id}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn instructions_match_case_and_space_insensitively() {
        assert!(matches_instruction(
            "Pick up the ketchup and place it in the basket.",
            "pick up the ketchup and place it in the basket"
        ));
        assert!(matches_instruction("  put the bowl  on the plate ", "put the bowl on the plate"));
        assert!(!matches_instruction("put the bowl on the stove", "put the bowl on the plate"));
    }
}
