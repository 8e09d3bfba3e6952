//! Frame reads of a [`Dataset`]: frame `t` of an episode from a camera, out of the parquet row
//! group that holds it (PNG / JPEG bytes) or the MP4 track (decoded from the last keyframe).
//!
//! Why a cache: a row group's frames of one camera are a column chunk of up to megabytes, and
//! without a page index arrow-rs decompresses the whole chunk to return one row. The decoded
//! rows of a row group are kept (and decoded video frames), bounded in bytes, so further reads
//! of the same row group only decode their PNG. A row group too large for an eighth of the
//! budget is not cached: its row is read alone, through the page index where the file has one
//! (our writer's 64 KiB pages: a frame's read decodes one page, not the episode's chunk). On a
//! dataset far larger than the budget (all of LIBERO), random reads mostly miss; the loader
//! benchmark (`examples/bench_lerobot.rs`) prints both figures.

use std::fs::File;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use super::cache::Cache;
use super::dataset::{Camera, Dataset};
use super::error::{LeRobotError, Result};
use super::mp4::{Codec, VideoTrack};
use super::{av1, frames, h264, table};
use crate::format::Image;

/// Default budget of a dataset's cache (a few hundred decoded 256×256 row groups or frames).
pub const DEFAULT_CACHE_BYTES: usize = 256 << 20;

#[derive(Clone, PartialEq, Eq, Hash)]
pub enum Key {
    /// A row group of one camera's column: (table, camera slot, row group).
    Rows(usize, usize, usize),
    /// A decoded video frame: (MP4 file, sample).
    Frame(PathBuf, usize),
}

pub enum Cached {
    /// The encoded frames of a row group, in row order.
    Rows(Vec<Vec<u8>>),
    Frame(Image),
}

pub type FrameCache = Cache<Key, Cached>;

/// Sample `s` of a video track, by its codec; other codecs are refused naming file and codec.
fn decode_video(path: &Path, f: &File, track: &VideoTrack, s: usize) -> Result<Image> {
    match &track.codec {
        Codec::Av1 { .. } => av1::decode_frame(path, f, track, s),
        Codec::H264 { .. } => h264::decode_frame(path, f, track, s),
        Codec::Other(fourcc) => Err(LeRobotError::video(
            path,
            format!(
                "codec '{fourcc}' is not decoded here (AV1 and H.264 only); re-encode with LeRobot's default \
                 vcodec (libsvtav1) or h264, or store the frames as images"
            ),
        )),
    }
}

impl Dataset {
    /// Replaces the cache of decoded row groups and frames by an empty one of `bytes` (0: none).
    pub fn set_cache_budget(&mut self, bytes: usize) {
        self.cache = FrameCache::new(bytes);
    }

    /// (entries, bytes) the cache holds now.
    pub fn cache_usage(&self) -> (usize, usize) {
        self.cache.usage()
    }

    fn track(&self, file: &Path) -> Result<Arc<VideoTrack>> {
        if let Some(t) = self.tracks.lock().ok().and_then(|m| m.get(file).cloned()) {
            return Ok(t);
        }
        let t = Arc::new(super::mp4::open(file)?);
        if let Ok(mut m) = self.tracks.lock() {
            m.insert(file.to_path_buf(), t.clone());
        }
        Ok(t)
    }

    /// Frame `t` of episode `i` from `camera`, upright (see `mapping.rs` on orientation).
    pub fn frame(&self, i: usize, t: usize, camera: Camera) -> Result<Image> {
        let e = self
            .episodes
            .get(i)
            .ok_or_else(|| LeRobotError::unsupported(&self.root, format!("no episode at position {i}")))?;
        if t >= e.len {
            return Err(LeRobotError::unsupported(
                &self.root,
                format!("episode {} has {} frames, frame {t} asked", e.index, e.len),
            ));
        }
        let key = self.key(camera)?;
        let slot = usize::from(camera == Camera::Wrist);
        let mut img = match &e.videos[slot] {
            Some(v) => {
                let track = self.track(&v.file)?;
                let ts = v.from_timestamp + t as f64 / self.info().fps;
                let s = track.sample_at(ts).ok_or_else(|| {
                    LeRobotError::video(&v.file, format!("no frame at {ts:.4} s (episode {}, frame {t})", e.index))
                })?;
                let ck = Key::Frame(v.file.clone(), s);
                match self.cache.get(&ck).as_deref() {
                    Some(Cached::Frame(img)) => img.clone(),
                    _ => {
                        let f = File::open(&v.file).map_err(|err| LeRobotError::io(&v.file, err))?;
                        let img = decode_video(&v.file, &f, &track, s)?;
                        let bytes = img.data.len();
                        self.cache.insert(ck, Arc::new(Cached::Frame(img.clone())), bytes);
                        img
                    }
                }
            }
            None => {
                let tbl = &self.tables[e.table];
                let row = e.row + t;
                let (group, first, _) = tbl.row_group_of(row)?;
                let ck = Key::Rows(e.table, slot, group);
                let rows = match self.cache.get(&ck) {
                    Some(c) => Some(c),
                    None if tbl.chunk_bytes(key, group).saturating_mul(8) <= self.cache.budget() => {
                        let b = tbl.read_group(&[key], group)?;
                        let rows = table::image_bytes(&tbl.path, &b, key)?;
                        let bytes = rows.iter().map(Vec::len).sum();
                        let c = Arc::new(Cached::Rows(rows));
                        self.cache.insert(ck, c.clone(), bytes);
                        Some(c)
                    }
                    None => None,
                };
                let missing = || LeRobotError::parquet(&tbl.path, format!("row {row} of {key} is missing"));
                let bytes = match rows.as_deref() {
                    Some(Cached::Rows(rows)) => rows.get(row - first).cloned().ok_or_else(missing)?,
                    Some(Cached::Frame(_)) => {
                        return Err(LeRobotError::parquet(&tbl.path, "cache entry of another kind"));
                    }
                    None => {
                        let b = tbl.read_row(&[key], group, row - first)?;
                        table::image_bytes(&tbl.path, &b, key)?.into_iter().next().ok_or_else(missing)?
                    }
                };
                frames::decode(&bytes).map_err(|reason| LeRobotError::Frame {
                    path: tbl.path.to_path_buf(),
                    column: key.into(),
                    row,
                    reason,
                })?
            }
        };
        if self.map.rotate_180 {
            img.rotate_180();
        }
        Ok(img)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_codec_other_than_av1_and_h264_is_refused_naming_file_and_codec() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("file-000.mp4");
        std::fs::write(&path, b"").unwrap();
        let track =
            VideoTrack { timescale: 1, width: 4, height: 4, codec: Codec::Other("hvc1".into()), samples: vec![] };
        let f = File::open(&path).unwrap();
        let e = decode_video(&path, &f, &track, 0).unwrap_err().to_string();
        assert!(e.contains(&path.display().to_string()) && e.contains("'hvc1'") && e.contains("AV1 and H.264"), "{e}");
    }
}
