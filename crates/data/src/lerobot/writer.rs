//! `Writer`: a LeRobot v3.0 dataset from our demos, frames as PNG inside the data parquet (the
//! `image` feature variant, as `HuggingFaceVLA/libero` stores them), so LeRobot's own
//! `LeRobotDataset` opens it and nothing needs a video encoder.
//!
//! Layout written (one data file, one episode-metadata file; LeRobot splits files at 100 MB,
//! which its reader does not require):
//! `meta/info.json`, `meta/tasks.parquet`, `meta/episodes/chunk-000/file-000.parquet`,
//! `meta/stats.json`, `data/chunk-000/file-000.parquet` (one row group per episode).
//! Features: `observation.images.image` (agentview), `observation.images.image2` (wrist, when
//! every episode has one), `observation.state` (8: eef pos, axis-angle, gripper qpos),
//! `action` (7), and LeRobot's `timestamp`, `frame_index`, `episode_index`, `index`,
//! `task_index`. Frames are upright (see `mapping.rs`).
//!
//! Everything goes to `<out>.tmp/` first and is renamed to `<out>` by `finish`, so a failed
//! conversion never leaves a half dataset under the final name.

use std::fs::File;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow_array::builder::{BinaryBuilder, FixedSizeListBuilder, Float32Builder, ListBuilder, StringBuilder};
use arrow_array::{ArrayRef, Float32Array, Int64Array, RecordBatch, StringArray, StructArray};
use arrow_schema::{DataType, Field, Fields, Schema};
use parquet::arrow::ArrowWriter;
use parquet::basic::Compression;
use parquet::file::properties::WriterProperties;
use serde_json::{json, Value};

use super::error::{LeRobotError, Result};
use super::frames;
use super::mapping::{ACTION_DIM, STATE_DIM};
use super::stats::{FeatureStats, ImageStats};
use crate::format::Image;

pub const AGENTVIEW: &str = "observation.images.image";
pub const WRIST: &str = "observation.images.image2";
const DATA_FILE: &str = "data/chunk-000/file-000.parquet";
const EPISODES_FILE: &str = "meta/episodes/chunk-000/file-000.parquet";

/// One episode handed to the writer; frames upright.
pub struct EpisodeIn<'a> {
    pub task: &'a str,
    pub agentview: &'a [Image],
    pub wrist: Option<&'a [Image]>,
    pub states: &'a [[f32; STATE_DIM]],
    pub actions: &'a [[f32; ACTION_DIM]],
}

struct EpisodeRow {
    index: usize,
    task: String,
    len: usize,
    from: usize,
}

pub struct Writer {
    out: PathBuf,
    tmp: PathBuf,
    fps: f64,
    size: (usize, usize),
    wrist: bool,
    data: ArrowWriter<File>,
    schema: Arc<Schema>,
    episodes: Vec<EpisodeRow>,
    tasks: Vec<String>,
    frames: usize,
    state_stats: FeatureStats,
    action_stats: FeatureStats,
    image_stats: [ImageStats; 2],
}

fn image_type() -> DataType {
    DataType::Struct(Fields::from(vec![
        Field::new("bytes", DataType::Binary, true),
        Field::new("path", DataType::Utf8, true),
    ]))
}

fn vector_type(n: usize) -> DataType {
    DataType::FixedSizeList(Arc::new(Field::new("element", DataType::Float32, true)), n as i32)
}

fn io(path: &Path) -> impl Fn(std::io::Error) -> LeRobotError + '_ {
    move |e| LeRobotError::io(path, e)
}

fn pq(path: &Path) -> impl Fn(parquet::errors::ParquetError) -> LeRobotError + '_ {
    move |e| LeRobotError::parquet(path, e)
}

/// Snappy as LeRobot; pages of at most 64 KiB, split row by row (write batch 1), so a reader with
/// the page index decodes the few frames of one page, not a whole episode's PNGs, per frame.
fn props() -> WriterProperties {
    WriterProperties::builder()
        .set_compression(Compression::SNAPPY)
        .set_data_page_size_limit(64 * 1024)
        .set_write_batch_size(1)
        .build()
}

/// Writes `batch` as the single row group of a new parquet file at `path`, with the schema
/// metadata given (pandas' index description for `tasks.parquet`).
fn write_table(path: &Path, batch: RecordBatch) -> Result<()> {
    let f = File::create(path).map_err(io(path))?;
    let mut w = ArrowWriter::try_new(f, batch.schema(), Some(props())).map_err(pq(path))?;
    w.write(&batch).map_err(pq(path))?;
    w.close().map_err(pq(path))?;
    Ok(())
}

fn write_json(path: &Path, v: &Value) -> Result<()> {
    let text = serde_json::to_string_pretty(v).map_err(|e| LeRobotError::field(path, "(file)", e.to_string()))?;
    std::fs::write(path, text + "\n").map_err(io(path))
}

impl Writer {
    /// Starts a dataset at `out` (which must not exist) with frames of `size` (H, W) and a wrist
    /// camera when `wrist`.
    pub fn create(out: &Path, fps: f64, size: (usize, usize), wrist: bool) -> Result<Self> {
        if out.exists() {
            return Err(LeRobotError::unsupported(out, "already exists; choose a new output directory"));
        }
        let tmp = PathBuf::from(format!("{}.tmp", out.display()));
        if tmp.exists() {
            std::fs::remove_dir_all(&tmp).map_err(io(&tmp))?;
        }
        for d in ["data/chunk-000", "meta/episodes/chunk-000"] {
            std::fs::create_dir_all(tmp.join(d)).map_err(io(&tmp))?;
        }
        let mut fields = vec![Field::new(AGENTVIEW, image_type(), true)];
        if wrist {
            fields.push(Field::new(WRIST, image_type(), true));
        }
        fields.extend([
            Field::new("observation.state", vector_type(STATE_DIM), true),
            Field::new("action", vector_type(ACTION_DIM), true),
            Field::new("timestamp", DataType::Float32, true),
            Field::new("frame_index", DataType::Int64, true),
            Field::new("episode_index", DataType::Int64, true),
            Field::new("index", DataType::Int64, true),
            Field::new("task_index", DataType::Int64, true),
        ]);
        let schema = Arc::new(Schema::new(fields));
        let data_path = tmp.join(DATA_FILE);
        let f = File::create(&data_path).map_err(io(&data_path))?;
        let data = ArrowWriter::try_new(f, schema.clone(), Some(props())).map_err(pq(&data_path))?;
        Ok(Self {
            out: out.into(),
            tmp,
            fps,
            size,
            wrist,
            data,
            schema,
            episodes: Vec::new(),
            tasks: Vec::new(),
            frames: 0,
            state_stats: FeatureStats::new(STATE_DIM),
            action_stats: FeatureStats::new(ACTION_DIM),
            image_stats: [ImageStats::default(), ImageStats::default()],
        })
    }

    fn images(&self, frames: &[Image]) -> Result<(ArrayRef, ImageStats)> {
        let mut b = BinaryBuilder::new();
        let mut paths = StringBuilder::new();
        let mut stats = ImageStats::default();
        for (t, img) in frames.iter().enumerate() {
            if (img.h, img.w) != self.size {
                return Err(LeRobotError::unsupported(
                    &self.out,
                    format!(
                        "episode {} frame {t} is {}x{}, the dataset's frames are {:?}",
                        self.episodes.len(),
                        img.h,
                        img.w,
                        self.size
                    ),
                ));
            }
            // Colour statistics from every 10th frame: LeRobot too estimates image stats from a sample.
            if t % 10 == 0 {
                stats.push(img);
            }
            let png = frames::encode_png(img).map_err(|r| LeRobotError::unsupported(&self.out, r))?;
            b.append_value(png);
            paths.append_null();
        }
        let s = StructArray::new(
            match image_type() {
                DataType::Struct(f) => f,
                _ => unreachable!(),
            },
            vec![Arc::new(b.finish()) as ArrayRef, Arc::new(paths.finish()) as ArrayRef],
            None,
        );
        Ok((Arc::new(s), stats))
    }

    /// Appends one episode (one row group of the data file).
    pub fn add_episode(&mut self, ep: &EpisodeIn<'_>) -> Result<()> {
        let n = ep.actions.len();
        let bad =
            |what: String| LeRobotError::unsupported(&self.out, format!("episode {}: {what}", self.episodes.len()));
        if n == 0 {
            return Err(bad("no frames".into()));
        }
        if ep.agentview.len() != n || ep.states.len() != n {
            return Err(bad(format!("{} frames and {} states for {n} actions", ep.agentview.len(), ep.states.len())));
        }
        if self.wrist != ep.wrist.is_some() || ep.wrist.is_some_and(|w| w.len() != n) {
            return Err(bad("wrist frames missing or of another length".into()));
        }
        let task_index = match self.tasks.iter().position(|t| t == ep.task) {
            Some(i) => i,
            None => {
                self.tasks.push(ep.task.to_string());
                self.tasks.len() - 1
            }
        };
        let index = self.episodes.len();
        let (av, av_stats) = self.images(ep.agentview)?;
        self.image_stats[0].merge(&av_stats);
        let mut cols: Vec<ArrayRef> = vec![av];
        if let Some(w) = ep.wrist {
            let (wr, wr_stats) = self.images(w)?;
            self.image_stats[1].merge(&wr_stats);
            cols.push(wr);
        }
        let vectors =
            |rows: &mut dyn Iterator<Item = &[f32]>, dim: usize| -> ArrayRef {
                let mut b = FixedSizeListBuilder::new(Float32Builder::new(), dim as i32)
                    .with_field(Arc::new(Field::new("element", DataType::Float32, true)));
                for r in rows {
                    b.values().append_slice(r);
                    b.append(true);
                }
                Arc::new(b.finish())
            };
        cols.push(vectors(&mut ep.states.iter().map(|r| r.as_slice()), STATE_DIM));
        cols.push(vectors(&mut ep.actions.iter().map(|r| r.as_slice()), ACTION_DIM));
        for s in ep.states {
            self.state_stats.push(s);
        }
        for a in ep.actions {
            self.action_stats.push(a);
        }
        let fps = self.fps;
        cols.push(Arc::new(Float32Array::from_iter_values((0..n).map(|t| (t as f64 / fps) as f32))));
        cols.push(Arc::new(Int64Array::from_iter_values((0..n).map(|t| t as i64))));
        cols.push(Arc::new(Int64Array::from_iter_values(std::iter::repeat_n(index as i64, n))));
        cols.push(Arc::new(Int64Array::from_iter_values((self.frames..self.frames + n).map(|i| i as i64))));
        cols.push(Arc::new(Int64Array::from_iter_values(std::iter::repeat_n(task_index as i64, n))));
        let batch = RecordBatch::try_new(self.schema.clone(), cols).map_err(|e| bad(e.to_string()))?;
        let data_path = self.tmp.join(DATA_FILE);
        self.data.write(&batch).map_err(pq(&data_path))?;
        self.data.flush().map_err(pq(&data_path))?;
        self.episodes.push(EpisodeRow { index, task: ep.task.to_string(), len: n, from: self.frames });
        self.frames += n;
        Ok(())
    }

    fn write_episodes(&self) -> Result<()> {
        let path = self.tmp.join(EPISODES_FILE);
        let n = self.episodes.len();
        let mut tasks =
            ListBuilder::new(StringBuilder::new()).with_field(Arc::new(Field::new("element", DataType::Utf8, true)));
        for e in &self.episodes {
            tasks.values().append_value(&e.task);
            tasks.append(true);
        }
        let ints = |f: &dyn Fn(&EpisodeRow) -> usize| -> ArrayRef {
            Arc::new(Int64Array::from_iter_values(self.episodes.iter().map(|e| f(e) as i64)))
        };
        let zeros = || -> ArrayRef { Arc::new(Int64Array::from_iter_values(std::iter::repeat_n(0, n))) };
        let cols: Vec<(&str, ArrayRef)> = vec![
            ("episode_index", ints(&|e| e.index)),
            ("tasks", Arc::new(tasks.finish())),
            ("length", ints(&|e| e.len)),
            ("data/chunk_index", zeros()),
            ("data/file_index", zeros()),
            ("dataset_from_index", ints(&|e| e.from)),
            ("dataset_to_index", ints(&|e| e.from + e.len)),
            ("meta/episodes/chunk_index", zeros()),
            ("meta/episodes/file_index", zeros()),
        ];
        let batch = RecordBatch::try_from_iter(cols).map_err(|e| LeRobotError::parquet(&path, e))?;
        write_table(&path, batch)
    }

    fn write_tasks(&self) -> Result<()> {
        let path = self.tmp.join("meta/tasks.parquet");
        let schema = Schema::new(vec![
            Field::new("task_index", DataType::Int64, true),
            Field::new(TASK_INDEX_COLUMN, DataType::Utf8, true),
        ])
        .with_metadata(std::collections::HashMap::from([("pandas".to_string(), pandas_index_metadata())]));
        let batch = RecordBatch::try_new(
            Arc::new(schema),
            vec![
                Arc::new(Int64Array::from_iter_values((0..self.tasks.len()).map(|i| i as i64))),
                Arc::new(StringArray::from_iter_values(&self.tasks)),
            ],
        )
        .map_err(|e| LeRobotError::parquet(&path, e))?;
        write_table(&path, batch)
    }

    fn info(&self) -> Value {
        let (h, w) = self.size;
        let image = json!({"dtype": "image", "shape": [h, w, 3], "names": ["height", "width", "channel"]});
        let scalar = |dtype: &str| json!({"dtype": dtype, "shape": [1], "names": null});
        let mut features = serde_json::Map::new();
        features.insert(AGENTVIEW.into(), image.clone());
        if self.wrist {
            features.insert(WRIST.into(), image);
        }
        features.insert(
            "observation.state".into(),
            json!({"dtype": "float32", "shape": [STATE_DIM], "names": {"motors": ["x", "y", "z", "axis_angle_x", "axis_angle_y", "axis_angle_z", "gripper_left", "gripper_right"]}}),
        );
        features.insert(
            "action".into(),
            json!({"dtype": "float32", "shape": [ACTION_DIM], "names": {"motors": ["x", "y", "z", "roll", "pitch", "yaw", "gripper"]}}),
        );
        features.insert("timestamp".into(), scalar("float32"));
        for k in ["frame_index", "episode_index", "index", "task_index"] {
            features.insert(k.into(), scalar("int64"));
        }
        json!({
            "codebase_version": super::info::CODEBASE_VERSION,
            "robot_type": "panda",
            "total_episodes": self.episodes.len(),
            "total_frames": self.frames,
            "total_tasks": self.tasks.len(),
            "chunks_size": 1000,
            "data_files_size_in_mb": 100,
            "video_files_size_in_mb": 500,
            "fps": self.fps,
            "splits": {"train": format!("0:{}", self.episodes.len())},
            "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
            "video_path": null,
            "features": features,
        })
    }

    fn stats(&self) -> Value {
        let idx = |n: usize| {
            let v: Vec<f64> = (0..n).map(|i| i as f64).collect();
            let mut s = FeatureStats::new(1);
            for x in v {
                s.push(&[x as f32]);
            }
            s.to_json()
        };
        let mut m = serde_json::Map::new();
        m.insert("observation.state".into(), self.state_stats.to_json());
        m.insert("action".into(), self.action_stats.to_json());
        m.insert(AGENTVIEW.into(), self.image_stats[0].to_json());
        if self.wrist {
            m.insert(WRIST.into(), self.image_stats[1].to_json());
        }
        m.insert("index".into(), idx(self.frames));
        Value::Object(m)
    }

    /// Closes the data file, writes the metadata and renames the dataset into place.
    pub fn finish(self) -> Result<PathBuf> {
        if self.episodes.is_empty() {
            return Err(LeRobotError::unsupported(&self.out, "no episodes to write"));
        }
        let data_path = self.tmp.join(DATA_FILE);
        let info = self.info();
        let stats = self.stats();
        self.write_episodes()?;
        self.write_tasks()?;
        write_json(&self.tmp.join("meta/info.json"), &info)?;
        write_json(&self.tmp.join("meta/stats.json"), &stats)?;
        let Self { data, tmp, out, .. } = self;
        data.close().map_err(pq(&data_path))?;
        std::fs::rename(&tmp, &out).map_err(io(&out))?;
        Ok(out)
    }
}

/// The column pandas stores an unnamed index in; LeRobot's `tasks.parquet` keeps the task
/// strings there.
const TASK_INDEX_COLUMN: &str = "__index_level_0__";

/// pandas' schema metadata saying the task strings are the frame's (unnamed) index: LeRobot
/// reads `tasks.parquet` with pandas and looks a task up by that index.
fn pandas_index_metadata() -> String {
    json!({
        "index_columns": [TASK_INDEX_COLUMN],
        "column_indexes": [{"name": null, "field_name": null, "pandas_type": "unicode", "numpy_type": "object", "metadata": {"encoding": "UTF-8"}}],
        "columns": [
            {"name": "task_index", "field_name": "task_index", "pandas_type": "int64", "numpy_type": "int64", "metadata": null},
            {"name": null, "field_name": TASK_INDEX_COLUMN, "pandas_type": "unicode", "numpy_type": "object", "metadata": null}
        ],
        "attributes": {},
        "creator": {"library": "vla-lt", "version": env!("CARGO_PKG_VERSION")},
        "pandas_version": "2.2.3"
    })
    .to_string()
}
