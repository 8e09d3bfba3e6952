//! The demonstrations one training run sees: per-task LIBERO files under a root directory (ours
//! from `vla datagen` or official ones, named `<task>_demo.hdf5`), a seeded per-task subset
//! (FULL / LT / any counts, paper §III-B), plus optional APA-augmented demos (paper §IV) and the
//! instruction each demo is trained with (Step 3 formatting on or off). With `val_demos`, a
//! seeded few demos of each task's selection are held out for the validation loss
//! ([`crate::holdout`]): they are in [`TrainingSet::val`], not in the training demos.
//!
//! Actions and proprioception of every kept demo are held in memory (a few MB for the whole
//! LIBERO-Core-FULL set); images stay on disk and are read frame by frame by the loader.
use crate::chunk_starts::{sample_frames, AugmentedChunks};
use crate::construct::{select_demos, AvailableDemos, DatasetSpec};
use crate::error::{DataError, Result};
use crate::format::DatasetReader;
use crate::holdout::hold_out;
use crate::instruction::format_original;
use crate::lerobot::{self, Mapping};
use crate::source::DemoSource;
#[cfg(feature = "lerobot")]
use crate::source::{lerobot_label, matches_instruction};
use crate::stream::DemoEntry;
use crate::task_set::DemoCount;
use crate::tasks::Task;
use std::path::{Path, PathBuf};

/// Proprioception per frame: ee position (3), ee axis-angle (3), gripper qpos (2).
pub const PROPRIO_DIM: usize = 8;

/// How augmented demos enter the run.
#[derive(Debug, Clone, Default)]
pub struct Augmentation {
    /// Directory of `vla augment` output (`*.hdf5`, one file per tail task).
    pub dir: Option<PathBuf>,
}

/// What to build.
#[derive(Debug, Clone)]
pub struct SetSpec<'a> {
    pub root: &'a Path,
    pub tasks: &'a [&'static Task],
    pub counts: &'a [DemoCount],
    pub subset_seed: u64,
    pub augmented_dir: Option<&'a Path>,
    /// APA Step 3: originals get "approach the X then VP1 and VP2", augmented "approach the X".
    pub format_instructions: bool,
    /// Demos per task held out of the selection for validation (0 = none).
    pub val_demos: usize,
}

impl<'a> SetSpec<'a> {
    /// The demos `counts` picks of `tasks` under `root` (subset seed 0), as they are: no
    /// augmented demos, original instructions, nothing held out.
    pub fn new(root: &'a Path, tasks: &'a [&'static Task], counts: &'a [DemoCount]) -> Self {
        Self { root, tasks, counts, subset_seed: 0, augmented_dir: None, format_instructions: false, val_demos: 0 }
    }
}

/// One demo of the run.
#[derive(Debug, Clone)]
pub struct DemoData {
    pub file: usize,
    /// Position of the demo in its file (numeric order).
    pub demo: usize,
    pub task: usize,
    pub augmented: bool,
    pub instruction: usize,
    pub actions: Vec<[f32; 7]>,
    pub proprio: Vec<[f32; PROPRIO_DIM]>,
}

pub struct TrainingSet {
    /// One source per task (then one per augmented file), with the path messages name: the HDF5
    /// file, or `<root>/#<task id>` for a task's episodes of a LeRobot dataset.
    pub files: Vec<(PathBuf, DemoSource)>,
    pub demos: Vec<DemoData>,
    /// The held-out validation demos (original demos only, task order then file order).
    pub val: Vec<DemoData>,
    pub instructions: Vec<String>,
    /// Task ids (`suite/name`) in task-index order.
    pub task_ids: Vec<String>,
    pub spec: DatasetSpec,
    pub image_size: (usize, usize),
}

fn io(path: &Path, e: impl std::fmt::Display) -> DataError {
    DataError::Stream { reason: format!("{}: {e}", path.display()) }
}

/// The file holding a task's demos under `root`. A LeRobot root is refused here: the commands
/// that need HDF5 files (APA's `vla augment`, which replays demos from their simulator states)
/// cannot use it.
pub fn task_file(root: &Path, task: &Task) -> Result<PathBuf> {
    if lerobot::is_lerobot(root) {
        return Err(DataError::Stream {
            reason: format!(
                "{} is a LeRobot dataset: it has no simulator states, init states or scene MJCF, which this \
                 command needs for {} (APA grafts head-demo segments by replaying them in the simulator); \
                 training reads it directly (data.root), APA needs HDF5 demos from `vla datagen`",
                root.display(),
                task.id()
            ),
        });
    }
    let candidates = [root.join(format!("{}_demo.hdf5", task.name)), root.join(format!("{}.hdf5", task.name))];
    candidates.iter().find(|p| p.is_file()).cloned().ok_or_else(|| DataError::Stream {
        reason: format!(
            "{} has no demonstrations of {} (expected {}); generate them with `vla datagen --out {}`",
            root.display(),
            task.id(),
            candidates[0].display(),
            root.display()
        ),
    })
}

fn intern(list: &mut Vec<String>, s: String) -> usize {
    list.iter().position(|x| *x == s).unwrap_or_else(|| {
        list.push(s);
        list.len() - 1
    })
}

/// One demo's actions and proprio rows.
type DemoSeries = (Vec<[f32; 7]>, Vec<[f32; PROPRIO_DIM]>);

fn load_demo(source: &DemoSource, path: &Path, i: usize) -> Result<DemoSeries> {
    match source {
        DemoSource::Hdf5(r) => load_hdf5_demo(r, path, i),
        #[cfg(feature = "lerobot")]
        DemoSource::LeRobot { dataset, episodes } => {
            let e = *episodes.get(i).ok_or_else(|| io(path, format!("no demo {i}")))?;
            Ok((dataset.actions(e).to_vec(), dataset.states(e).to_vec()))
        }
    }
}

fn load_hdf5_demo(reader: &DatasetReader, path: &Path, i: usize) -> Result<DemoSeries> {
    let actions = reader.actions(i).map_err(|e| io(path, e))?;
    let p = reader.proprio(i).map_err(|e| io(path, e))?;
    let proprio = p
        .ee_states
        .iter()
        .zip(&p.gripper_states)
        .map(|(e, g)| [e[0], e[1], e[2], e[3], e[4], e[5], g[0], g[1]])
        .collect::<Vec<_>>();
    if proprio.len() != actions.len() {
        return Err(io(path, format!("demo {i}: {} proprio rows for {} actions", proprio.len(), actions.len())));
    }
    Ok((actions, proprio))
}

/// The augmented demos in `dir` (`vla augment`'s `<task>_apa.hdf5` files, in name order) of
/// the tasks in `s`, each assigned to its tail task by its `apa_tail_task` attribute; demos of
/// other tasks are skipped.
fn load_augmented(
    s: &SetSpec<'_>,
    dir: &Path,
    files: &mut Vec<(PathBuf, DemoSource)>,
    demos: &mut Vec<DemoData>,
    instructions: &mut Vec<String>,
) -> Result<()> {
    let mut paths: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| io(dir, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "hdf5"))
        .collect();
    paths.sort();
    for path in paths {
        let reader = DatasetReader::open(&path).map_err(|e| io(&path, e))?;
        let fi = files.len();
        for i in 0..reader.num_demos() {
            let extra = reader.demo_extra(i).map_err(|e| io(&path, e))?;
            let tail = match extra.get("apa_tail_task") {
                Some(crate::format::AttrValue::Text(t)) => t.clone(),
                _ => {
                    return Err(io(
                        &path,
                        format!("demo {i} has no apa_tail_task attribute (not written by `vla augment`)"),
                    ))
                }
            };
            let Some(ti) = s.tasks.iter().position(|t| t.id() == tail) else { continue };
            let short = reader.header().language_instruction().unwrap_or_default().to_string();
            let text = if s.format_instructions { short } else { s.tasks[ti].instruction.to_string() };
            let instr = intern(instructions, text);
            let (actions, proprio) = load_hdf5_demo(&reader, &path, i)?;
            demos.push(DemoData { file: fi, demo: i, task: ti, augmented: true, instruction: instr, actions, proprio });
        }
        files.push((path, DemoSource::Hdf5(reader)));
    }
    Ok(())
}

/// A LeRobot episode's task string names `task` when it reads as LIBERO's language of it
/// (`Task.language`, what the published LeRobot LIBERO datasets hold) or as its BDDL
/// `:language` line (what LIBERO's HDF5 files, and so our exports of them, hold).
#[cfg(feature = "lerobot")]
fn is_task(lerobot_task: &str, task: &Task) -> bool {
    matches_instruction(lerobot_task, task.instruction) || matches_instruction(lerobot_task, task.bddl_language)
}

/// One source per task of `s`: a LeRobot dataset's episodes of that task (matched by
/// instruction), or the task's HDF5 file.
fn task_sources(s: &SetSpec<'_>, mapping: &Mapping) -> Result<Vec<(PathBuf, DemoSource)>> {
    if !lerobot::is_lerobot(s.root) {
        let mut files = Vec::new();
        for task in s.tasks {
            let path = task_file(s.root, task)?;
            let reader = DatasetReader::open(&path).map_err(|e| io(&path, e))?;
            files.push((path, DemoSource::Hdf5(reader)));
        }
        return Ok(files);
    }
    lerobot_sources(s, mapping)
}

/// The LeRobot case of [`task_sources`]; a build without the `lerobot` feature says so.
#[cfg(not(feature = "lerobot"))]
fn lerobot_sources(s: &SetSpec<'_>, _mapping: &Mapping) -> Result<Vec<(PathBuf, DemoSource)>> {
    Err(DataError::Stream { reason: lerobot::unsupported_build(s.root) })
}

/// The LeRobot case of [`task_sources`]: one dataset shared by every task's source.
#[cfg(feature = "lerobot")]
fn lerobot_sources(s: &SetSpec<'_>, mapping: &Mapping) -> Result<Vec<(PathBuf, DemoSource)>> {
    let dataset = std::sync::Arc::new(
        lerobot::Dataset::open(s.root, mapping).map_err(|e| DataError::Stream { reason: e.to_string() })?,
    );
    let registry: Vec<&Task> = crate::tasks::all_tasks().collect();
    let unmatched: Vec<&str> =
        dataset.tasks().into_iter().filter(|t| !registry.iter().any(|r| is_task(t, r))).collect();
    if !unmatched.is_empty() {
        tracing::warn!(
            "{}: {} of its tasks match no registry task and are not used: {:?}",
            s.root.display(),
            unmatched.len(),
            unmatched
        );
    }
    let mut files = Vec::new();
    for task in s.tasks {
        let episodes: Vec<usize> =
            dataset.episodes().iter().enumerate().filter(|(_, e)| is_task(&e.task, task)).map(|(i, _)| i).collect();
        if episodes.is_empty() {
            return Err(DataError::Stream {
                reason: format!(
                    "LeRobot dataset {} has no episodes of task {} (instruction '{}'); its tasks are {:?}",
                    s.root.display(),
                    task.id(),
                    task.instruction,
                    dataset.tasks()
                ),
            });
        }
        files.push((lerobot_label(s.root, &task.id()), DemoSource::LeRobot { dataset: dataset.clone(), episodes }));
    }
    Ok(files)
}

impl TrainingSet {
    /// `build_with` with the default LeRobot feature mapping.
    pub fn build(s: &SetSpec<'_>) -> Result<Self> {
        Self::build_with(s, &Mapping::default())
    }

    /// Builds the set; `mapping` applies when `s.root` is a LeRobot dataset.
    pub fn build_with(s: &SetSpec<'_>, mapping: &Mapping) -> Result<Self> {
        let mut files = task_sources(s, mapping)?;
        let mut available = Vec::new();
        for (task, (_, src)) in s.tasks.iter().zip(&files) {
            available.push(AvailableDemos { task: task.id(), demos: src.demo_names() });
        }
        let spec = hold_out(select_demos(&available, s.counts, s.subset_seed)?, s.val_demos, s.subset_seed)?;
        let mut instructions = Vec::new();
        let mut demos = Vec::new();
        let mut val = Vec::new();
        let mut image_size = None;
        for (ti, (task, sel)) in s.tasks.iter().zip(&spec.tasks).enumerate() {
            let (path, reader) = &files[ti];
            let names = reader.demo_names();
            let text =
                if s.format_instructions { format_original(task.instruction)? } else { task.instruction.to_string() };
            let instr = intern(&mut instructions, text);
            for (list, out) in [(&sel.demos, &mut demos), (&sel.val_demos, &mut val)] {
                for name in list {
                    let i = names.iter().position(|n| n == name).ok_or_else(|| io(path, format!("no demo {name}")))?;
                    let (actions, proprio) = load_demo(reader, path, i)?;
                    let size = reader.image_size(path, i)?;
                    if *image_size.get_or_insert(size) != size {
                        return Err(io(path, format!("{name}: frames are {size:?}, other files {:?}", image_size)));
                    }
                    out.push(DemoData {
                        file: ti,
                        demo: i,
                        task: ti,
                        augmented: false,
                        instruction: instr,
                        actions,
                        proprio,
                    });
                }
            }
        }
        if let Some(dir) = s.augmented_dir {
            load_augmented(s, dir, &mut files, &mut demos, &mut instructions)?;
        }
        if demos.is_empty() {
            return Err(DataError::Stream { reason: "the training set is empty".into() });
        }
        Ok(Self {
            files,
            demos,
            val,
            instructions,
            task_ids: s.tasks.iter().map(|t| t.id()).collect(),
            spec,
            image_size: image_size.unwrap_or((0, 0)),
        })
    }

    /// Stream entries, one per demo in `demos` order (originals first, then augmented), so a
    /// sample's `entry` indexes `demos` directly.
    pub fn entries(&self) -> Vec<DemoEntry> {
        self.entries_with(1, AugmentedChunks::Pad)
    }

    /// [`Self::entries`] with each augmented demo's sampled frames limited by `rule` for chunks
    /// of `chunk` actions ([`sample_frames`]); an entry's `len` is then the number of frames that
    /// start samples, while the loader still reads the demo's whole action sequence.
    pub fn entries_with(&self, chunk: usize, rule: AugmentedChunks) -> Vec<DemoEntry> {
        self.demos
            .iter()
            .map(|d| DemoEntry {
                task: d.task,
                instruction: d.instruction,
                len: sample_frames(d.actions.len(), chunk, d.augmented, rule),
                file: d.file,
                demo: d.demo,
                augmented: d.augmented,
            })
            .collect()
    }

    /// Checks that every demo has eye-in-hand frames; the first one without names its file and
    /// dataset (`data/demo_N/obs/eye_in_hand_rgb`). Runs that use the wrist camera call this
    /// before training, so missing frames never surface as a failed step.
    pub fn require_wrist(&self) -> Result<()> {
        for d in self.demos.iter().chain(&self.val) {
            let (path, reader) = &self.files[d.file];
            if !reader.has_wrist(path, d.demo)? {
                return Err(DataError::MissingWrist { path: path.clone(), dataset: reader.wrist_location(d.demo) });
            }
        }
        Ok(())
    }

    pub fn total_frames(&self) -> usize {
        self.demos.iter().map(|d| d.actions.len()).sum()
    }

    /// Every action of the training set (for normalization statistics).
    pub fn all_actions(&self) -> impl Iterator<Item = &[f32; 7]> {
        self.demos.iter().flat_map(|d| d.actions.iter())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The error of building core:1 from a root holding only `meta/info.json` (v3.0).
    fn build_on_bare_info(root: &Path) -> String {
        std::fs::create_dir_all(root.join("meta")).unwrap();
        std::fs::write(root.join("meta/info.json"), r#"{"codebase_version": "v3.0"}"#).unwrap();
        let tasks = crate::task_set::parse_task_set("core:1").unwrap();
        let counts = crate::task_set::parse_counts("all", &tasks).unwrap();
        TrainingSet::build(&SetSpec::new(root, &tasks, &counts)).err().map(|e| e.to_string()).unwrap_or_default()
    }

    /// A LeRobot root met by a build without the `lerobot` feature (what `policy` and the Python
    /// wheel compile) is refused as such, not opened as HDF5 files.
    #[cfg(not(feature = "lerobot"))]
    #[test]
    fn a_lerobot_root_without_the_feature_says_the_build_lacks_it() {
        let dir = tempfile::tempdir().unwrap();
        let e = build_on_bare_info(dir.path());
        assert!(e.contains(&dir.path().display().to_string()) && e.contains("no LeRobot support"), "{e}");
        assert!(!e.contains("hdf5"), "{e}");
    }

    /// With the feature, the same root is opened as LeRobot: the error is about its contents.
    #[cfg(feature = "lerobot")]
    #[test]
    fn a_lerobot_root_with_the_feature_is_read_as_lerobot() {
        let dir = tempfile::tempdir().unwrap();
        let e = build_on_bare_info(dir.path());
        assert!(e.contains("meta/info.json") && !e.contains("no LeRobot support"), "{e}");
    }
}
