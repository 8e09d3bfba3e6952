//! Resumable demo output for data generation: one demo per "part" file, merged at the end.
//!
//! A part is a complete one-demo LIBERO-layout file (`<dir>/demo_000042.hdf5`) written
//! through `DatasetWriter`, i.e. to `demo_000042.hdf5.tmp` and renamed when complete. A killed
//! datagen therefore leaves at most a stray `.tmp`, which `finished()` never lists and the next
//! write of that index replaces; a rerun asks `finished()` / `is_finished()` and generates only
//! the missing indices. `merge_parts` assembles the finished parts, in index order, into the
//! per-task file (itself written atomically), renumbering them `demo_0..demo_{n-1}`; parts
//! stored in the output's image convention are copied as HDF5 objects without recompression.
//!
//! `write_copy` goes the other way, one demo of a merged file back into a part, so that a task
//! file can be grown by more demos and merged again.
//!
//! One process per part directory: two writers of the same index would share a `.tmp` name.

use std::path::{Path, PathBuf};

use super::error::{FormatError, Result};
use super::layout::{DatasetHeader, Demo};
use super::reader::DatasetReader;
use super::validate::validate;
use super::writer::DatasetWriter;

const PART_PREFIX: &str = "demo_";
const PART_SUFFIX: &str = ".hdf5";

/// A directory of part files; see the module docs.
#[derive(Debug, Clone)]
pub struct PartDir {
    dir: PathBuf,
}

/// What `merge_parts` wrote.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MergeSummary {
    pub path: PathBuf,
    pub demos: usize,
    pub frames: usize,
    /// `parts[k]` is the part index that became `demo_k`.
    pub parts: Vec<usize>,
}

/// Part index of a finished part's file name, `None` for anything else (`.tmp` included).
fn parse_part_name(name: &str) -> Option<usize> {
    let digits = name.strip_prefix(PART_PREFIX)?.strip_suffix(PART_SUFFIX)?;
    if digits.is_empty() || !digits.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    digits.parse().ok()
}

impl PartDir {
    /// Opens (creating if needed) a part directory.
    pub fn create(dir: impl AsRef<Path>) -> Result<Self> {
        let dir = dir.as_ref().to_path_buf();
        std::fs::create_dir_all(&dir).map_err(|e| FormatError::io(&dir, e))?;
        Ok(Self { dir })
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// `<dir>/demo_<index, 6 digits>.hdf5`.
    pub fn part_path(&self, index: usize) -> PathBuf {
        self.dir.join(format!("{PART_PREFIX}{index:06}{PART_SUFFIX}"))
    }

    /// Writes demo `index` as its own part, atomically; replaces an existing part of that index.
    pub fn write(&self, index: usize, header: &DatasetHeader, demo: &Demo) -> Result<PathBuf> {
        let mut w = DatasetWriter::create(self.part_path(index), header)?;
        w.add_demo(demo)?;
        w.finish()
    }

    /// Writes demo `i` of an existing file as part `index`, atomically, under the file's own
    /// header: its groups are copied as HDF5 objects (frames not recompressed, attributes such
    /// as `source_seed` kept). How a merged task file is unpacked to grow it by more demos.
    pub fn write_copy(&self, index: usize, src: &DatasetReader, i: usize) -> Result<PathBuf> {
        let mut w = DatasetWriter::create(self.part_path(index), src.header())?;
        w.add_demo_from(src, i)?;
        w.finish()
    }

    /// Whether part `index` has been completely written.
    pub fn is_finished(&self, index: usize) -> bool {
        self.part_path(index).is_file()
    }

    /// Indices of all completely written parts, ascending. `.tmp` files and other names are ignored.
    pub fn finished(&self) -> Result<Vec<usize>> {
        let entries = std::fs::read_dir(&self.dir).map_err(|e| FormatError::io(&self.dir, e))?;
        let mut out = Vec::new();
        for entry in entries {
            let entry = entry.map_err(|e| FormatError::io(&self.dir, e))?;
            let is_file = entry.file_type().map(|t| t.is_file()).unwrap_or(false);
            if let (true, Some(i)) = (is_file, entry.file_name().to_str().and_then(parse_part_name)) {
                out.push(i);
            }
        }
        out.sort_unstable();
        Ok(out)
    }

    /// Deletes `.tmp` leftovers of killed writes; returns how many.
    pub fn remove_stale_tmp(&self) -> Result<usize> {
        let entries = std::fs::read_dir(&self.dir).map_err(|e| FormatError::io(&self.dir, e))?;
        let mut n = 0;
        for entry in entries {
            let entry = entry.map_err(|e| FormatError::io(&self.dir, e))?;
            let name = entry.file_name();
            let Some(name) = name.to_str() else { continue };
            if name.strip_suffix(".tmp").and_then(parse_part_name).is_some() {
                std::fs::remove_file(entry.path()).map_err(|e| FormatError::io(&entry.path(), e))?;
                n += 1;
            }
        }
        Ok(n)
    }

    /// Opens part `index` for reading.
    pub fn open(&self, index: usize) -> Result<DatasetReader> {
        DatasetReader::open(self.part_path(index))
    }

    /// The demo stored in part `index` (frames upright).
    pub fn read(&self, index: usize) -> Result<Demo> {
        self.open(index)?.read_demo(0)
    }
}

/// Merges every finished part of `dir` (ascending index) into `out_path`, atomically.
/// Each part is validated first; a part of another task (different language instruction) or
/// with other than one demo is an error. Returns which part became which demo.
pub fn merge_parts(dir: impl AsRef<Path>, header: &DatasetHeader, out_path: impl AsRef<Path>) -> Result<MergeSummary> {
    let parts = PartDir { dir: dir.as_ref().to_path_buf() };
    let out_path = out_path.as_ref();
    let indices = parts.finished()?;
    if indices.is_empty() {
        return Err(FormatError::invalid_input(
            out_path,
            "data",
            format!("no finished parts (demo_<i>.hdf5) in {}", parts.dir.display()),
        ));
    }
    let mut w = DatasetWriter::create(out_path, header)?;
    for &idx in &indices {
        let part_path = parts.part_path(idx);
        validate(&part_path)?;
        let r = DatasetReader::open(&part_path)?;
        if r.num_demos() != 1 {
            return Err(FormatError::inconsistent(
                &part_path,
                "data",
                format!("a part holds one demo, found {}", r.num_demos()),
            ));
        }
        let want = header.language_instruction();
        let got = r.header().language_instruction();
        if want != got {
            return Err(FormatError::inconsistent(
                &part_path,
                "data.attrs['problem_info']",
                format!("language_instruction {got:?} differs from the merge header's {want:?}"),
            ));
        }
        w.add_demo_from(&r, 0)?;
    }
    let (demos, frames) = (w.num_demos(), w.total_frames());
    let path = w.finish()?;
    tracing::info!(path = %path.display(), demos, frames, "merged demo parts");
    Ok(MergeSummary { path, demos, frames, parts: indices })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn part_names() {
        assert_eq!(parse_part_name("demo_000042.hdf5"), Some(42));
        assert_eq!(parse_part_name("demo_7.hdf5"), Some(7));
        assert_eq!(parse_part_name("demo_000042.hdf5.tmp"), None);
        assert_eq!(parse_part_name("demo_.hdf5"), None);
        assert_eq!(parse_part_name("merged.hdf5"), None);
        let d = PartDir { dir: PathBuf::from("/p") };
        assert_eq!(d.part_path(42), PathBuf::from("/p/demo_000042.hdf5"));
    }
}
