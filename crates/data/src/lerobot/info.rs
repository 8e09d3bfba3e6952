//! `meta/info.json` of a LeRobot dataset: codebase version, fps, path templates and features.
//!
//! Only v3.0 is read. v2.x stored one parquet file (and one MP4 per camera) per episode and
//! `meta/episodes.jsonl` instead of `meta/episodes/*.parquet`; LeRobot converts those with its
//! own `convert_dataset_v21_to_v30` script, which the refusal names.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use serde_json::Value;

use super::error::{LeRobotError, Result};

/// The codebase version this module reads and writes.
pub const CODEBASE_VERSION: &str = "v3.0";
/// `info.json` relative to the dataset root.
pub const INFO_PATH: &str = "meta/info.json";

/// One entry of `features`: dtype (`float32`, `int64`, `image`, `video`, `string`, ...), shape
/// and the optional names / info LeRobot keeps with it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Feature {
    pub dtype: String,
    pub shape: Vec<usize>,
    #[serde(default, skip_serializing_if = "Value::is_null")]
    pub names: Value,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub info: Option<Value>,
}

impl Feature {
    /// Frames stored as MP4 (`video`) or as PNG / JPEG bytes inside parquet (`image`).
    pub fn is_visual(&self) -> bool {
        self.dtype == "video" || self.dtype == "image"
    }
    /// Width of a vector feature (`[8]` → 8; a scalar `[1]` → 1).
    pub fn width(&self) -> usize {
        self.shape.iter().product()
    }
}

/// `meta/info.json`. Fields LeRobot adds that we do not use are kept in `extra` so a rewrite
/// keeps them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Info {
    pub codebase_version: String,
    #[serde(default)]
    pub robot_type: Option<String>,
    pub total_episodes: usize,
    pub total_frames: usize,
    pub total_tasks: usize,
    #[serde(default = "default_chunks_size")]
    pub chunks_size: usize,
    pub fps: f64,
    pub data_path: String,
    #[serde(default)]
    pub video_path: Option<String>,
    pub features: BTreeMap<String, Feature>,
    #[serde(flatten)]
    pub extra: BTreeMap<String, Value>,
}

fn default_chunks_size() -> usize {
    1000
}

/// True when `root` holds a `meta/info.json` (the mark of a LeRobot dataset; HDF5 roots have none).
pub fn is_lerobot(root: &Path) -> bool {
    root.join(INFO_PATH).is_file()
}

/// Fills `{name}` / `{name:03d}` placeholders of a LeRobot path template. Pure function.
pub fn fill_template(template: &str, values: &[(&str, &str)], numbers: &[(&str, usize)]) -> String {
    let mut out = String::with_capacity(template.len() + 16);
    let mut rest = template;
    while let Some(open) = rest.find('{') {
        out.push_str(&rest[..open]);
        let Some(close) = rest[open..].find('}') else {
            out.push_str(&rest[open..]);
            return out;
        };
        let inner = &rest[open + 1..open + close];
        let (name, spec) = inner.split_once(':').unwrap_or((inner, ""));
        if let Some((_, v)) = values.iter().find(|(n, _)| *n == name) {
            out.push_str(v);
        } else if let Some((_, n)) = numbers.iter().find(|(k, _)| *k == name) {
            // Python's `{x:03d}`: zero-padded to the given width.
            let width = spec.trim_end_matches('d').trim_start_matches('0').parse::<usize>().unwrap_or(0);
            out.push_str(&format!("{n:0width$}"));
        } else {
            out.push_str(&rest[open..=open + close]);
        }
        rest = &rest[open + close + 1..];
    }
    out.push_str(rest);
    out
}

impl Info {
    /// Reads and checks `root/meta/info.json`: a v3.0 dataset with positive fps.
    pub fn load(root: &Path) -> Result<Self> {
        let path = root.join(INFO_PATH);
        let text = std::fs::read_to_string(&path).map_err(|e| LeRobotError::io(&path, e))?;
        let raw: Value = serde_json::from_str(&text)
            .map_err(|e| LeRobotError::field(&path, "(file)", format!("not valid JSON: {e}")))?;
        let version = raw.get("codebase_version").and_then(Value::as_str).ok_or_else(|| {
            LeRobotError::field(&path, "codebase_version", "missing or not a string (not a LeRobot dataset?)")
        })?;
        check_version(&path, version)?;
        let info: Info =
            serde_json::from_value(raw).map_err(|e| LeRobotError::field(&path, "(schema)", e.to_string()))?;
        if !(info.fps.is_finite() && info.fps > 0.0) {
            return Err(LeRobotError::field(&path, "fps", format!("must be positive, found {}", info.fps)));
        }
        Ok(info)
    }

    /// `data/chunk-XXX/file-YYY.parquet` for a chunk and file index.
    pub fn data_file(&self, root: &Path, chunk: usize, file: usize) -> PathBuf {
        root.join(fill_template(&self.data_path, &[], &[("chunk_index", chunk), ("file_index", file)]))
    }

    /// The MP4 of camera `key` for a chunk and file index (`None` without `video_path`).
    pub fn video_file(&self, root: &Path, key: &str, chunk: usize, file: usize) -> Option<PathBuf> {
        let t = self.video_path.as_ref()?;
        Some(root.join(fill_template(t, &[("video_key", key)], &[("chunk_index", chunk), ("file_index", file)])))
    }

    pub fn feature(&self, key: &str) -> Option<&Feature> {
        self.features.get(key)
    }
}

/// Accepts "v3.0" (and later 3.x minor versions, which LeRobot keeps readable); refuses the rest.
fn check_version(path: &Path, found: &str) -> Result<()> {
    let digits = found.trim_start_matches('v');
    let major = digits.split('.').next().and_then(|m| m.parse::<u32>().ok());
    match major {
        Some(3) => Ok(()),
        Some(2) => Err(LeRobotError::Version {
            path: path.into(),
            found: found.into(),
            hint: "convert it with LeRobot's `python -m lerobot.datasets.v30.convert_dataset_v21_to_v30 --repo-id=...`"
                .into(),
        }),
        _ => Err(LeRobotError::Version { path: path.into(), found: found.into(), hint: "expected 'v3.0'".into() }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn templates_fill_like_python_format() {
        let t = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet";
        assert_eq!(fill_template(t, &[], &[("chunk_index", 0), ("file_index", 12)]), "data/chunk-000/file-012.parquet");
        let v = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4";
        assert_eq!(
            fill_template(v, &[("video_key", "observation.images.image")], &[("chunk_index", 1), ("file_index", 2)]),
            "videos/observation.images.image/chunk-001/file-002.mp4"
        );
        assert_eq!(fill_template("a/{unknown}/b", &[], &[]), "a/{unknown}/b");
        assert_eq!(fill_template("{chunk_index}", &[], &[("chunk_index", 7)]), "7");
    }

    #[test]
    fn versions_other_than_3_are_refused_with_the_file_named() {
        let p = Path::new("/d/meta/info.json");
        assert!(check_version(p, "v3.0").is_ok());
        let e = check_version(p, "v2.1").unwrap_err().to_string();
        assert!(
            e.contains("/d/meta/info.json") && e.contains("v2.1") && e.contains("convert_dataset_v21_to_v30"),
            "{e}"
        );
        let e = check_version(p, "v9").unwrap_err().to_string();
        assert!(e.contains("'v9'"), "{e}");
    }
}
