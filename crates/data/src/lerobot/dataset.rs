//! `Dataset`: random access into a LeRobot v3.0 dataset on disk.
//!
//! `open` reads `meta/info.json`, `meta/tasks.parquet`, every `meta/episodes/*/*.parquet` and the
//! non-image columns of the data files the episodes point at (actions and states of the whole
//! dataset: a few tens of MB for all of LIBERO), and checks that each episode's rows are where
//! its metadata says. Frames are read one at a time (`access.rs`): from parquet (the row group
//! holding that row, then PNG / JPEG decoding) or from MP4 (the file's sample table parsed once,
//! then decoding from the last keyframe), through a cache of decoded row groups and frames.
//! `Dataset` is `Send + Sync`; loader threads share it.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use super::access::{FrameCache, DEFAULT_CACHE_BYTES};
use super::error::{LeRobotError, Result};
use super::info::Info;
use super::mapping::{Mapping, Resolved, ACTION_DIM, STATE_DIM};
use super::mp4::VideoTrack;
use super::table::{self, Table};

/// One of the two cameras the model reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Camera {
    Agentview,
    Wrist,
}

#[derive(Debug, Clone)]
pub(super) struct VideoRef {
    pub(super) file: PathBuf,
    pub(super) from_timestamp: f64,
}

/// One episode as the metadata describes it.
#[derive(Debug, Clone)]
pub struct Episode {
    /// `episode_index`.
    pub index: usize,
    /// Its task (the first of `tasks`; LIBERO episodes have one).
    pub task: String,
    pub len: usize,
    pub(super) table: usize,
    /// First row of the episode in its data file.
    pub(super) row: usize,
    pub(super) videos: [Option<VideoRef>; 2],
}

pub struct Dataset {
    pub(super) root: PathBuf,
    info: Info,
    pub(super) map: Resolved,
    pub(super) episodes: Vec<Episode>,
    pub(super) tables: Vec<Table>,
    actions: Vec<Vec<[f32; ACTION_DIM]>>,
    states: Vec<Vec<[f32; STATE_DIM]>>,
    pub(super) tracks: Mutex<BTreeMap<PathBuf, Arc<VideoTrack>>>,
    /// Decoded row groups and video frames (`access.rs`).
    pub(super) cache: FrameCache,
}

const EPISODES_DIR: &str = "meta/episodes";
const TASKS_PATH: &str = "meta/tasks.parquet";

/// `meta/episodes/chunk-*/file-*.parquet`, sorted.
fn episode_files(root: &Path) -> Result<Vec<PathBuf>> {
    let dir = root.join(EPISODES_DIR);
    let rd = std::fs::read_dir(&dir).map_err(|e| LeRobotError::io(&dir, e))?;
    let mut out = Vec::new();
    for chunk in rd.filter_map(|e| e.ok()).map(|e| e.path()).filter(|p| p.is_dir()) {
        let rd = std::fs::read_dir(&chunk).map_err(|e| LeRobotError::io(&chunk, e))?;
        out.extend(
            rd.filter_map(|e| e.ok()).map(|e| e.path()).filter(|p| p.extension().is_some_and(|x| x == "parquet")),
        );
    }
    out.sort();
    if out.is_empty() {
        return Err(LeRobotError::Missing { path: dir, what: "episode metadata (chunk-*/file-*.parquet)".into() });
    }
    Ok(out)
}

/// `task_index` → task string from `meta/tasks.parquet` (the task is the pandas index column).
fn read_tasks(root: &Path) -> Result<BTreeMap<usize, String>> {
    let path = root.join(TASKS_PATH);
    let t = Table::open(&path)?;
    let text_col = ["task", "__index_level_0__"]
        .into_iter()
        .find(|c| t.has_column(c))
        .ok_or_else(|| LeRobotError::column(&path, "task", format!("missing (columns: {})", t.columns().join(", "))))?;
    let b = t.read(&[text_col, "task_index"])?;
    let texts = table::strings(&path, &b, text_col)?;
    let idx = table::usizes(&path, &b, "task_index")?;
    Ok(idx.into_iter().zip(texts).collect())
}

fn rows<const N: usize>(flat: &[f64]) -> Vec<[f32; N]> {
    flat.chunks_exact(N).map(|c| std::array::from_fn(|i| c[i] as f32)).collect()
}

impl Dataset {
    /// Opens the dataset at `root` with the feature mapping `mapping` (see `mapping.rs`).
    pub fn open(root: &Path, mapping: &Mapping) -> Result<Self> {
        let info = Info::load(root)?;
        let info_path = root.join(super::info::INFO_PATH);
        let map = mapping.resolve(&info).map_err(|r| LeRobotError::field(&info_path, "features", r))?;
        let tasks = read_tasks(root)?;
        let cams: [Option<&str>; 2] = [Some(map.agentview.as_str()), map.wrist.as_deref()];
        let is_video = |k: &str| info.feature(k).is_some_and(|f| f.dtype == "video");

        let mut tables: Vec<Table> = Vec::new();
        let mut table_of: BTreeMap<(usize, usize), usize> = BTreeMap::new();
        let mut episodes = Vec::new();
        for path in episode_files(root)? {
            let t = Table::open(&path)?;
            let mut cols = vec!["episode_index", "length", "data/chunk_index", "data/file_index", "dataset_from_index"];
            let has_tasks = t.has_column("tasks");
            if has_tasks {
                cols.push("tasks");
            }
            let vcols: Vec<[String; 3]> = cams
                .iter()
                .flatten()
                .filter(|k| is_video(k))
                .map(|k| {
                    [
                        format!("videos/{k}/chunk_index"),
                        format!("videos/{k}/file_index"),
                        format!("videos/{k}/from_timestamp"),
                    ]
                })
                .collect();
            let vrefs: Vec<&str> = vcols.iter().flatten().map(String::as_str).collect();
            cols.extend(&vrefs);
            let b = t.read(&cols)?;
            let index = table::usizes(&path, &b, "episode_index")?;
            let length = table::usizes(&path, &b, "length")?;
            let dchunk = table::usizes(&path, &b, "data/chunk_index")?;
            let dfile = table::usizes(&path, &b, "data/file_index")?;
            let from = table::usizes(&path, &b, "dataset_from_index")?;
            let ep_tasks = if has_tasks { Some(table::string_lists(&path, &b, "tasks")?) } else { None };
            let mut video_cols = Vec::new();
            for [c, f, ts] in &vcols {
                video_cols.push((
                    table::usizes(&path, &b, c)?,
                    table::usizes(&path, &b, f)?,
                    table::f64s(&path, &b, ts)?,
                ));
            }
            for r in 0..index.len() {
                let task = match &ep_tasks {
                    Some(t) => t[r].first().cloned().unwrap_or_default(),
                    None => tasks.values().next().cloned().unwrap_or_default(),
                };
                let key = (dchunk[r], dfile[r]);
                let ti = match table_of.get(&key) {
                    Some(&i) => i,
                    None => {
                        tables.push(Table::open(&info.data_file(root, key.0, key.1))?);
                        table_of.insert(key, tables.len() - 1);
                        tables.len() - 1
                    }
                };
                let mut videos: [Option<VideoRef>; 2] = [None, None];
                let mut vc = video_cols.iter();
                for (slot, cam) in cams.iter().enumerate() {
                    let Some(k) = cam else { continue };
                    if !is_video(k) {
                        continue;
                    }
                    let Some((c, f, ts)) = vc.next() else { continue };
                    let file = info.video_file(root, k, c[r], f[r]).ok_or_else(|| {
                        LeRobotError::field(&info_path, "video_path", format!("missing, but '{k}' is a video feature"))
                    })?;
                    videos[slot] = Some(VideoRef { file, from_timestamp: ts[r] });
                }
                // `dataset_from_index` is global; the row inside the file is found below.
                episodes.push((
                    Episode { index: index[r], task, len: length[r], table: ti, row: from[r], videos },
                    from[r],
                ));
            }
        }
        episodes.sort_by_key(|(e, _)| e.index);

        // Actions and states, and each episode's first row inside its data file.
        let mut by_table: Vec<Vec<usize>> = vec![Vec::new(); tables.len()];
        for (i, (e, _)) in episodes.iter().enumerate() {
            by_table[e.table].push(i);
        }
        let mut actions = vec![Vec::new(); episodes.len()];
        let mut states = vec![Vec::new(); episodes.len()];
        for (ti, eps) in by_table.iter().enumerate() {
            let t = &tables[ti];
            let b = t.read(&["episode_index", map.action.as_str(), map.state.as_str()])?;
            let ep_col = table::usizes(&t.path, &b, "episode_index")?;
            let a = table::float_rows(&t.path, &b, &map.action, ACTION_DIM)?;
            let s = table::float_rows(&t.path, &b, &map.state, STATE_DIM)?;
            for &i in eps {
                let e = &mut episodes[i].0;
                let start = ep_col.iter().position(|&x| x == e.index).ok_or_else(|| {
                    LeRobotError::parquet(
                        &t.path,
                        format!("no rows of episode {} (the episode metadata points here)", e.index),
                    )
                })?;
                let n = ep_col[start..].iter().take_while(|&&x| x == e.index).count();
                if n != e.len {
                    return Err(LeRobotError::parquet(
                        &t.path,
                        format!("episode {} has {n} contiguous rows, its metadata says length {}", e.index, e.len),
                    ));
                }
                if n == 0 {
                    return Err(LeRobotError::parquet(&t.path, format!("episode {} is empty", e.index)));
                }
                e.row = start;
                actions[i] = rows(&a[start * ACTION_DIM..(start + n) * ACTION_DIM]);
                states[i] = rows(&s[start * STATE_DIM..(start + n) * STATE_DIM]);
            }
        }
        let episodes: Vec<Episode> = episodes.into_iter().map(|(e, _)| e).collect();
        for e in &episodes {
            for v in e.videos.iter().flatten() {
                if !v.file.is_file() {
                    return Err(LeRobotError::Missing {
                        path: v.file.clone(),
                        what: format!("video of episode {} (meta/episodes points here)", e.index),
                    });
                }
            }
        }
        Ok(Self {
            root: root.into(),
            info,
            map,
            episodes,
            tables,
            actions,
            states,
            tracks: Mutex::new(BTreeMap::new()),
            cache: FrameCache::new(DEFAULT_CACHE_BYTES),
        })
    }

    pub fn root(&self) -> &Path {
        &self.root
    }
    pub fn info(&self) -> &Info {
        &self.info
    }
    pub fn mapping(&self) -> &Resolved {
        &self.map
    }
    /// Episodes in `episode_index` order.
    pub fn episodes(&self) -> &[Episode] {
        &self.episodes
    }
    /// The distinct task strings, in first-episode order.
    pub fn tasks(&self) -> Vec<&str> {
        let mut out: Vec<&str> = Vec::new();
        for e in &self.episodes {
            if !out.contains(&e.task.as_str()) {
                out.push(&e.task);
            }
        }
        out
    }
    /// Actions of episode `i` (position in [`Dataset::episodes`]).
    pub fn actions(&self, i: usize) -> &[[f32; ACTION_DIM]] {
        &self.actions[i]
    }
    /// 8-d states of episode `i`.
    pub fn states(&self, i: usize) -> &[[f32; STATE_DIM]] {
        &self.states[i]
    }
    pub fn has_wrist(&self) -> bool {
        self.map.wrist.is_some()
    }

    pub(super) fn key(&self, camera: Camera) -> Result<&str> {
        match camera {
            Camera::Agentview => Ok(&self.map.agentview),
            Camera::Wrist => self.map.wrist.as_deref().ok_or_else(|| {
                LeRobotError::unsupported(&self.root, "the dataset has no wrist camera (see data.lerobot.wrist)")
            }),
        }
    }

    /// (H, W) of a camera's frames as `info.json` declares them.
    pub fn frame_size(&self, camera: Camera) -> Result<(usize, usize)> {
        let key = self.key(camera)?;
        let f =
            self.info.feature(key).ok_or_else(|| LeRobotError::unsupported(&self.root, format!("no feature {key}")))?;
        let chw = f.names.get(0).and_then(|n| n.as_str()).is_some_and(|n| n.starts_with("chan"));
        match (f.shape.as_slice(), chw) {
            ([_, h, w], true) => Ok((*h, *w)),
            ([h, w, _], false) => Ok((*h, *w)),
            _ => Err(LeRobotError::field(
                &self.root.join(super::info::INFO_PATH),
                key,
                format!("shape {:?} is not an image", f.shape),
            )),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dataset_is_send_and_sync() {
        fn check<T: Send + Sync>() {}
        check::<Dataset>();
    }
}
