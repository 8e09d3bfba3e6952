//! Parquet access for LeRobot tables through arrow-rs: a file's metadata (and page index, where
//! the file has one) read once, then column projections (of the whole file, of one row group, or
//! of one row, which decodes only the pages holding it), and typed column extraction that
//! accepts what pyarrow / HF `datasets` write (int32 or int64 indices, float32 or float64 values,
//! list / large list / fixed-size list vectors, `struct<bytes, path>` images).

use std::fs::File;
use std::path::Path;
use std::sync::Arc;

use arrow_array::cast::AsArray;
use arrow_array::types::{Float32Type, Float64Type, Int32Type, Int64Type};
use arrow_array::{Array, ArrayRef, RecordBatch};
use bytes::Bytes;
use parquet::arrow::arrow_reader::{
    ArrowReaderMetadata, ArrowReaderOptions, ParquetRecordBatchReaderBuilder, RowSelection, RowSelector,
};
use parquet::arrow::ProjectionMask;
use parquet::file::metadata::PageIndexPolicy;

use super::error::{LeRobotError, Result};

/// An open parquet file: its path, its bytes mapped into memory, and its metadata (schema, row
/// groups), parsed once.
///
/// Why mapped: a read through `File` copies every page it needs into a fresh buffer (a kernel
/// copy, an allocation and its page faults per read), which cost about as much as decoding the
/// PNG a random frame read is for; a mapping hands the decoder slices of the page cache.
#[derive(Clone)]
pub struct Table {
    pub path: Arc<Path>,
    bytes: Bytes,
    meta: ArrowReaderMetadata,
}

impl Table {
    /// Opens `path` and parses its footer. A truncated or non-parquet file fails here, naming it.
    pub fn open(path: &Path) -> Result<Self> {
        if !path.is_file() {
            return Err(LeRobotError::Missing { path: path.into(), what: "parquet file".into() });
        }
        let f = File::open(path).map_err(|e| LeRobotError::io(path, e))?;
        // SAFETY: the mapping is read-only and dataset files are inputs nobody writes while we
        // train; a file truncated under a running reader would fault (as with any mapped file).
        let map = unsafe { memmap2::Mmap::map(&f) }.map_err(|e| LeRobotError::io(path, e))?;
        let bytes = Bytes::from_owner(map);
        let meta = ArrowReaderMetadata::load(
            &bytes,
            ArrowReaderOptions::new().with_offset_index_policy(PageIndexPolicy::Optional),
        )
        .map_err(|e| LeRobotError::parquet(path, format!("not a readable parquet file (truncated?): {e}")))?;
        Ok(Self { path: path.into(), bytes, meta })
    }

    pub fn num_rows(&self) -> usize {
        usize::try_from(self.meta.metadata().file_metadata().num_rows()).unwrap_or(0)
    }

    pub fn has_column(&self, name: &str) -> bool {
        self.meta.schema().index_of(name).is_ok()
    }

    /// Root column names, in file order.
    pub fn columns(&self) -> Vec<String> {
        self.meta.schema().fields().iter().map(|f| f.name().clone()).collect()
    }

    fn mask(&self, columns: &[&str]) -> Result<ProjectionMask> {
        let mut idx = Vec::with_capacity(columns.len());
        for c in columns {
            let i = self.meta.schema().index_of(c).map_err(|_| {
                LeRobotError::column(&self.path, c, format!("not in the file (columns: {})", self.columns().join(", ")))
            })?;
            idx.push(i);
        }
        Ok(ProjectionMask::roots(self.meta.parquet_schema(), idx))
    }

    fn run(&self, b: ParquetRecordBatchReaderBuilder<Bytes>) -> Result<Vec<RecordBatch>> {
        let reader = b.build().map_err(|e| LeRobotError::parquet(&self.path, e))?;
        reader
            .collect::<std::result::Result<Vec<_>, _>>()
            .map_err(|e| LeRobotError::parquet(&self.path, format!("cannot decode (truncated or corrupt?): {e}")))
    }

    /// A reader over the mapped bytes with the parsed metadata: no I/O and nothing to fail.
    fn builder(&self) -> ParquetRecordBatchReaderBuilder<Bytes> {
        ParquetRecordBatchReaderBuilder::new_with_metadata(self.bytes.clone(), self.meta.clone())
    }

    /// Every row of `columns`.
    pub fn read(&self, columns: &[&str]) -> Result<Vec<RecordBatch>> {
        let mask = self.mask(columns)?;
        self.run(self.builder().with_projection(mask).with_batch_size(8192))
    }

    /// The row group holding file row `row`: (group, its first file row, its row count).
    pub fn row_group_of(&self, row: usize) -> Result<(usize, usize, usize)> {
        let mut first = 0usize;
        for (g, rg) in self.meta.metadata().row_groups().iter().enumerate() {
            let n = usize::try_from(rg.num_rows()).unwrap_or(0);
            if row < first + n {
                return Ok((g, first, n));
            }
            first += n;
        }
        Err(LeRobotError::parquet(&self.path, format!("row {row} asked, the file has {first}")))
    }

    /// Compressed bytes of `column`'s chunk in row group `group` (0 if either is unknown).
    pub fn chunk_bytes(&self, column: &str, group: usize) -> usize {
        let Ok(root) = self.meta.schema().index_of(column) else { return 0 };
        let Some(rg) = self.meta.metadata().row_groups().get(group) else { return 0 };
        let leaves = self.meta.parquet_schema().columns().len();
        (0..leaves)
            .filter(|&c| self.meta.parquet_schema().get_column_root_idx(c) == root)
            .map(|c| usize::try_from(rg.column(c).compressed_size()).unwrap_or(0))
            .sum()
    }

    /// Row `offset` of row group `group` of `columns`. With the file's page index (our writer
    /// writes small pages and the index) only the pages holding the row are read and decoded;
    /// without one, arrow-rs decodes the chunk and skips to the row.
    pub fn read_row(&self, columns: &[&str], group: usize, offset: usize) -> Result<Vec<RecordBatch>> {
        let mask = self.mask(columns)?;
        let selection = RowSelection::from(vec![RowSelector::skip(offset), RowSelector::select(1)]);
        self.run(
            self.builder()
                .with_projection(mask)
                .with_row_groups(vec![group])
                .with_row_selection(selection)
                .with_batch_size(1),
        )
    }

    /// Every row of row group `group` of `columns`.
    pub fn read_group(&self, columns: &[&str], group: usize) -> Result<Vec<RecordBatch>> {
        let mask = self.mask(columns)?;
        self.run(self.builder().with_projection(mask).with_row_groups(vec![group]).with_batch_size(8192))
    }
}

fn column<'a>(path: &Path, b: &'a RecordBatch, name: &str) -> Result<&'a ArrayRef> {
    b.column_by_name(name).ok_or_else(|| LeRobotError::column(path, name, "missing"))
}

/// Integer column (int64 or int32) as i64, nulls refused.
pub fn i64s(path: &Path, batches: &[RecordBatch], name: &str) -> Result<Vec<i64>> {
    let mut out = Vec::new();
    for b in batches {
        let a = column(path, b, name)?;
        if a.null_count() > 0 {
            return Err(LeRobotError::column(path, name, "has null values"));
        }
        if let Some(p) = a.as_primitive_opt::<Int64Type>() {
            out.extend(p.values().iter().copied());
        } else if let Some(p) = a.as_primitive_opt::<Int32Type>() {
            out.extend(p.values().iter().map(|&v| i64::from(v)));
        } else {
            return Err(LeRobotError::column(path, name, format!("expected integers, found {}", a.data_type())));
        }
    }
    Ok(out)
}

/// Non-negative integer column as usize.
pub fn usizes(path: &Path, batches: &[RecordBatch], name: &str) -> Result<Vec<usize>> {
    i64s(path, batches, name)?
        .into_iter()
        .map(|v| usize::try_from(v).map_err(|_| LeRobotError::column(path, name, format!("negative value {v}"))))
        .collect()
}

/// Float column (float32 or float64) as f64.
pub fn f64s(path: &Path, batches: &[RecordBatch], name: &str) -> Result<Vec<f64>> {
    let mut out = Vec::new();
    for b in batches {
        let a = column(path, b, name)?;
        push_floats(path, name, a.as_ref(), &mut out)?;
    }
    Ok(out)
}

fn push_floats(path: &Path, name: &str, a: &dyn Array, out: &mut Vec<f64>) -> Result<()> {
    if a.null_count() > 0 {
        return Err(LeRobotError::column(path, name, "has null values"));
    }
    if let Some(p) = a.as_primitive_opt::<Float32Type>() {
        out.extend(p.values().iter().map(|&v| f64::from(v)));
    } else if let Some(p) = a.as_primitive_opt::<Float64Type>() {
        out.extend(p.values().iter().copied());
    } else {
        return Err(LeRobotError::column(path, name, format!("expected floats, found {}", a.data_type())));
    }
    Ok(())
}

/// Vector column (list, large list or fixed-size list of floats), every row of `width` values,
/// flattened row-major.
pub fn float_rows(path: &Path, batches: &[RecordBatch], name: &str, width: usize) -> Result<Vec<f64>> {
    let mut out = Vec::new();
    for b in batches {
        let a = column(path, b, name)?;
        if a.null_count() > 0 {
            return Err(LeRobotError::column(path, name, "has null rows"));
        }
        let before = out.len();
        let rows = a.len();
        if let Some(l) = a.as_fixed_size_list_opt() {
            for i in 0..rows {
                push_floats(path, name, l.value(i).as_ref(), &mut out)?;
            }
        } else if let Some(l) = a.as_list_opt::<i32>() {
            for i in 0..rows {
                push_floats(path, name, l.value(i).as_ref(), &mut out)?;
            }
        } else if let Some(l) = a.as_list_opt::<i64>() {
            for i in 0..rows {
                push_floats(path, name, l.value(i).as_ref(), &mut out)?;
            }
        } else {
            return Err(LeRobotError::column(
                path,
                name,
                format!("expected a list of floats, found {}", a.data_type()),
            ));
        }
        if out.len() - before != rows * width {
            return Err(LeRobotError::column(
                path,
                name,
                format!("expected {width} values per row, found {} values in {rows} rows", out.len() - before),
            ));
        }
    }
    Ok(out)
}

/// String column (utf8 or large utf8).
pub fn strings(path: &Path, batches: &[RecordBatch], name: &str) -> Result<Vec<String>> {
    let mut out = Vec::new();
    for b in batches {
        let a = column(path, b, name)?;
        push_strings(path, name, a.as_ref(), &mut out)?;
    }
    Ok(out)
}

fn push_strings(path: &Path, name: &str, a: &dyn Array, out: &mut Vec<String>) -> Result<()> {
    if a.null_count() > 0 {
        return Err(LeRobotError::column(path, name, "has null values"));
    }
    if let Some(s) = a.as_string_opt::<i32>() {
        out.extend(s.iter().map(|v| v.unwrap_or_default().to_string()));
    } else if let Some(s) = a.as_string_opt::<i64>() {
        out.extend(s.iter().map(|v| v.unwrap_or_default().to_string()));
    } else if let Some(s) = a.as_string_view_opt() {
        out.extend(s.iter().map(|v| v.unwrap_or_default().to_string()));
    } else {
        return Err(LeRobotError::column(path, name, format!("expected strings, found {}", a.data_type())));
    }
    Ok(())
}

/// List-of-strings column (an episode's `tasks`).
pub fn string_lists(path: &Path, batches: &[RecordBatch], name: &str) -> Result<Vec<Vec<String>>> {
    let mut out = Vec::new();
    for b in batches {
        let a = column(path, b, name)?;
        let n = a.len();
        for i in 0..n {
            let mut row = Vec::new();
            if let Some(l) = a.as_list_opt::<i32>() {
                push_strings(path, name, l.value(i).as_ref(), &mut row)?;
            } else if let Some(l) = a.as_list_opt::<i64>() {
                push_strings(path, name, l.value(i).as_ref(), &mut row)?;
            } else {
                return Err(LeRobotError::column(
                    path,
                    name,
                    format!("expected a list of strings, found {}", a.data_type()),
                ));
            }
            out.push(row);
        }
    }
    Ok(out)
}

/// Encoded frames of an image column (`struct<bytes: binary, path: string>`, HF `Image`), or of a
/// plain binary column.
pub fn image_bytes(path: &Path, batches: &[RecordBatch], name: &str) -> Result<Vec<Vec<u8>>> {
    let mut out = Vec::new();
    for b in batches {
        let a = column(path, b, name)?;
        let bytes: &dyn Array = match a.as_struct_opt() {
            Some(s) => s
                .column_by_name("bytes")
                .ok_or_else(|| LeRobotError::column(path, name, "image struct has no 'bytes' field"))?
                .as_ref(),
            None => a.as_ref(),
        };
        if bytes.null_count() > 0 {
            return Err(LeRobotError::column(
                path,
                name,
                "has frames without embedded bytes (frames stored as separate files are not read)",
            ));
        }
        if let Some(v) = bytes.as_binary_opt::<i32>() {
            out.extend(v.iter().map(|x| x.unwrap_or_default().to_vec()));
        } else if let Some(v) = bytes.as_binary_opt::<i64>() {
            out.extend(v.iter().map(|x| x.unwrap_or_default().to_vec()));
        } else if let Some(v) = bytes.as_binary_view_opt() {
            out.extend(v.iter().map(|x| x.unwrap_or_default().to_vec()));
        } else {
            return Err(LeRobotError::column(path, name, format!("expected image bytes, found {}", bytes.data_type())));
        }
    }
    Ok(out)
}
