//! Thin helpers over hdf5-metno that turn every failure into a `FormatError` naming the file
//! and the object: opening files, finding groups/datasets, checking shapes/dtypes, and writing
//! chunked gzip datasets (attributes are in `attrs.rs`).
//!
//! hdf5-metno silences the C library's error printing when it initialises, so failures
//! reach us as `hdf5::Error` values and nothing is printed to stderr.

use std::path::Path;

use hdf5::types::{FloatSize, IntSize, TypeDescriptor};
use hdf5::{Dataset, File, Group, H5Type};
use ndarray::ArrayView2;

use super::error::{shape_str, FormatError, Result};

/// gzip level used for every dataset we write (4: most of level 9's ratio at a fraction of its cost).
pub(crate) const GZIP_LEVEL: u8 = 4;
/// Row cap of the chunks of per-step (non-image) datasets.
pub(crate) const CHUNK_ROWS: usize = 1024;

/// Opens an existing file read-only; missing file → `Io`, unreadable → `NotHdf5`.
pub(crate) fn open_file(path: &Path) -> Result<File> {
    let meta = std::fs::metadata(path).map_err(|e| FormatError::io(path, e))?;
    if !meta.is_file() {
        return Err(FormatError::NotHdf5 { path: path.into(), detail: "not a regular file".into() });
    }
    let file = File::with_options()
        .with_fapl(|p| p.sec2())
        .open(path)
        .map_err(|e| FormatError::NotHdf5 { path: path.into(), detail: e.to_string() })?;
    set_cloexec(&file);
    Ok(file)
}

/// Marks an open file's descriptor close-on-exec. libhdf5 1.10 opens files without O_CLOEXEC
/// and holds an flock on them, so a child process spawned while a file is open inherits the
/// descriptor and keeps the lock after we close it; h5py then fails on that file with "unable
/// to lock file". Only valid for files opened with the sec2 driver (handle = `int` fd), which
/// is how this module opens and creates every file.
pub(crate) fn set_cloexec(file: &File) {
    use hdf5_sys::h5f::H5Fget_vfd_handle;
    use hdf5_sys::h5p::H5P_DEFAULT;
    let mut handle: *mut std::ffi::c_void = std::ptr::null_mut();
    let id = file.id();
    // SAFETY: for the sec2 driver H5Fget_vfd_handle stores a pointer to the driver's `int fd`,
    // valid while the file is open; fcntl on a valid fd has no memory effects.
    hdf5::sync::sync(|| unsafe {
        if H5Fget_vfd_handle(id, H5P_DEFAULT, &mut handle) >= 0 && !handle.is_null() {
            let fd = *(handle as *const std::ffi::c_int);
            let flags = libc::fcntl(fd, libc::F_GETFD);
            if flags >= 0 {
                libc::fcntl(fd, libc::F_SETFD, flags | libc::FD_CLOEXEC);
            }
        }
    });
}

pub(crate) fn group(path: &Path, parent: &Group, name: &str, full: &str) -> Result<Group> {
    if !parent.link_exists(name) {
        return Err(FormatError::missing(path, full, "group"));
    }
    parent.group(name).map_err(|e| FormatError::hdf5(path, full, e))
}

pub(crate) fn dataset(path: &Path, parent: &Group, name: &str, full: &str) -> Result<Dataset> {
    if !link_exists(parent, name) {
        return Err(FormatError::missing(path, full, "dataset"));
    }
    parent.dataset(name).map_err(|e| FormatError::hdf5(path, full, e))
}

/// `link_exists` for a possibly nested name (`obs/agentview_rgb`): checks each level, since
/// HDF5 errors (rather than answering false) when an intermediate group is missing.
pub(crate) fn link_exists(parent: &Group, name: &str) -> bool {
    let mut prefix = String::new();
    for part in name.split('/') {
        if !prefix.is_empty() {
            prefix.push('/');
        }
        prefix.push_str(part);
        if !parent.link_exists(&prefix) {
            return false;
        }
    }
    true
}

pub(crate) fn descriptor(path: &Path, obj: &str, dtype: hdf5::Result<hdf5::Datatype>) -> Result<TypeDescriptor> {
    dtype.and_then(|t| t.to_descriptor()).map_err(|e| FormatError::hdf5(path, obj, e))
}

/// The datatype of a dataset as a descriptor.
pub(crate) fn dataset_type(path: &Path, ds: &Dataset, obj: &str) -> Result<TypeDescriptor> {
    descriptor(path, obj, ds.dtype())
}

/// Human name of a type descriptor in messages (`f64`, `u8`, `vlen str`, ...).
pub(crate) fn type_name(t: &TypeDescriptor) -> String {
    match t {
        TypeDescriptor::Float(FloatSize::U4) => "f32".into(),
        TypeDescriptor::Float(FloatSize::U8) => "f64".into(),
        TypeDescriptor::Unsigned(s) => format!("u{}", *s as usize * 8),
        TypeDescriptor::Integer(s) => format!("i{}", *s as usize * 8),
        other => other.to_string(),
    }
}

/// Checks a shape against a pattern where `None` is a free dimension (and `Some(n)` fixed),
/// and returns it; `expected` is the pattern as messages show it (`[T,7]`).
pub(crate) fn check_shape(
    path: &Path,
    obj: &str,
    shape: &[usize],
    pattern: &[Option<usize>],
    expected: &str,
) -> Result<()> {
    let ok = shape.len() == pattern.len() && shape.iter().zip(pattern).all(|(s, p)| p.is_none_or(|p| p == *s));
    if ok {
        Ok(())
    } else {
        Err(FormatError::Shape {
            path: path.into(),
            object: obj.to_string(),
            expected: expected.to_string(),
            found: shape_str(shape),
        })
    }
}

/// Requires a float (f32/f64) dataset.
pub(crate) fn require_float(path: &Path, ds: &Dataset, obj: &str) -> Result<()> {
    match dataset_type(path, ds, obj)? {
        TypeDescriptor::Float(_) => Ok(()),
        other => Err(FormatError::Dtype {
            path: path.into(),
            object: obj.to_string(),
            expected: "f32 or f64".into(),
            found: type_name(&other),
        }),
    }
}

/// Requires a u8 dataset (images).
pub(crate) fn require_u8(path: &Path, ds: &Dataset, obj: &str) -> Result<()> {
    match dataset_type(path, ds, obj)? {
        TypeDescriptor::Unsigned(IntSize::U1) => Ok(()),
        other => Err(FormatError::Dtype {
            path: path.into(),
            object: obj.to_string(),
            expected: "u8".into(),
            found: type_name(&other),
        }),
    }
}

/// Requires a numeric (int, uint, bool or float) dataset (rewards / dones).
pub(crate) fn require_numeric(path: &Path, ds: &Dataset, obj: &str) -> Result<()> {
    match dataset_type(path, ds, obj)? {
        TypeDescriptor::Float(_)
        | TypeDescriptor::Integer(_)
        | TypeDescriptor::Unsigned(_)
        | TypeDescriptor::Boolean => Ok(()),
        other => Err(FormatError::Dtype {
            path: path.into(),
            object: obj.to_string(),
            expected: "integer or float".into(),
            found: type_name(&other),
        }),
    }
}

/// Reads a whole dataset flattened, converting to `T` (f32 ↔ f64, int → u8, ...).
pub(crate) fn read_all<T: H5Type>(path: &Path, ds: &Dataset, obj: &str) -> Result<Vec<T>> {
    ds.read_raw::<T>().map_err(|e| FormatError::hdf5(path, obj, e))
}

/// Splits a flat row-major buffer into fixed-width rows.
pub(crate) fn rows<T: Copy + Default, const N: usize>(flat: &[T]) -> Vec<[T; N]> {
    flat.chunks_exact(N)
        .map(|c| {
            let mut r = [T::default(); N];
            r.copy_from_slice(c);
            r
        })
        .collect()
}

/// Writes a [rows, cols] f64 matrix, chunked by up to `CHUNK_ROWS` rows, gzip.
pub(crate) fn write_matrix(
    path: &Path,
    g: &Group,
    name: &str,
    obj: &str,
    rows: usize,
    cols: usize,
    data: &[f64],
) -> Result<()> {
    let view =
        ArrayView2::from_shape((rows, cols), data).map_err(|e| FormatError::invalid_input(path, obj, e.to_string()))?;
    g.new_dataset_builder()
        .with_data(view)
        .chunk((rows.clamp(1, CHUNK_ROWS), cols.max(1)))
        .deflate(GZIP_LEVEL)
        .create(name)
        .map(|_| ())
        .map_err(|e| FormatError::hdf5(path, obj, e))
}

/// Writes a [T] u8 vector, chunked, gzip.
pub(crate) fn write_u8_vec(path: &Path, g: &Group, name: &str, obj: &str, data: &[u8]) -> Result<()> {
    g.new_dataset_builder()
        .with_data(data)
        .chunk(data.len().clamp(1, CHUNK_ROWS * 8))
        .deflate(GZIP_LEVEL)
        .create(name)
        .map(|_| ())
        .map_err(|e| FormatError::hdf5(path, obj, e))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shape_patterns() {
        let p = Path::new("/f.hdf5");
        assert!(check_shape(p, "a", &[5, 7], &[None, Some(7)], "[T,7]").is_ok());
        let e = check_shape(p, "a", &[5, 6], &[None, Some(7)], "[T,7]").unwrap_err();
        assert_eq!(e.to_string(), "a in /f.hdf5: expected shape [T,7], found [5,6]");
        assert!(check_shape(p, "a", &[5], &[None, Some(7)], "[T,7]").is_err());
    }

    #[test]
    fn rows_split() {
        let r: Vec<[f32; 2]> = rows(&[1.0, 2.0, 3.0, 4.0]);
        assert_eq!(r, vec![[1.0, 2.0], [3.0, 4.0]]);
    }
}
