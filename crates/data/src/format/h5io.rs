//! Thin helpers over hdf5-metno that turn every failure into a `FormatError` naming the file
//! and the object: opening files, finding groups/datasets, reading attributes of whatever
//! string/number type h5py wrote, checking shapes/dtypes, and writing chunked gzip datasets.
//!
//! hdf5-metno silences the C library's error printing when it initialises, so failures
//! reach us as `hdf5::Error` values and nothing is printed to stderr.

use std::path::Path;

use hdf5::types::{FloatSize, IntSize, TypeDescriptor, VarLenAscii, VarLenUnicode};
use hdf5::{Attribute, Dataset, File, Group, H5Type, Location};
use ndarray::ArrayView2;

use super::error::{shape_str, FormatError, Result};
use super::layout::AttrValue;

/// gzip level used for every dataset we write (4: most of level 9's ratio at a fraction of its cost).
pub(crate) const GZIP_LEVEL: u8 = 4;
/// Row cap of the chunks of per-step (non-image) datasets.
pub(crate) const CHUNK_ROWS: usize = 1024;

/// `group.attrs['name']`, h5py-style, as an object name in messages.
pub(crate) fn attr_obj(group: &str, name: &str) -> String {
    format!("{group}.attrs['{name}']")
}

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
    if std::env::var_os("XX_NO_CLOEXEC").is_some() { return; }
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

pub(crate) fn has_attr(loc: &Location, name: &str) -> bool {
    loc.attr_names().map(|n| n.iter().any(|a| a == name)).unwrap_or(false)
}

fn attr(path: &Path, loc: &Location, group: &str, name: &str) -> Result<Attribute> {
    if !has_attr(loc, name) {
        return Err(FormatError::missing(path, &attr_obj(group, name), "attribute"));
    }
    loc.attr(name).map_err(|e| FormatError::hdf5(path, &attr_obj(group, name), e))
}

fn descriptor(path: &Path, obj: &str, dtype: hdf5::Result<hdf5::Datatype>) -> Result<TypeDescriptor> {
    dtype
        .and_then(|t| t.to_descriptor())
        .map_err(|e| FormatError::hdf5(path, obj, e))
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

fn is_string(t: &TypeDescriptor) -> bool {
    matches!(
        t,
        TypeDescriptor::VarLenUnicode
            | TypeDescriptor::VarLenAscii
            | TypeDescriptor::FixedAscii(_)
            | TypeDescriptor::FixedUnicode(_)
    )
}

/// Reads a string attribute stored as variable-length or fixed-length, ASCII or UTF-8.
pub(crate) fn read_str_attr(path: &Path, loc: &Location, group: &str, name: &str) -> Result<String> {
    let obj = attr_obj(group, name);
    let a = attr(path, loc, group, name)?;
    let t = descriptor(path, &obj, a.dtype())?;
    let h5 = |e: hdf5::Error| FormatError::hdf5(path, &obj, e);
    let mut values: Vec<String> = match &t {
        TypeDescriptor::VarLenUnicode => {
            a.read_raw::<VarLenUnicode>().map_err(h5)?.iter().map(|s| s.as_str().to_string()).collect()
        }
        TypeDescriptor::VarLenAscii => {
            a.read_raw::<VarLenAscii>().map_err(h5)?.iter().map(|s| s.as_str().to_string()).collect()
        }
        TypeDescriptor::FixedAscii(n) | TypeDescriptor::FixedUnicode(n) => {
            read_fixed_strings(&a, *n).map_err(|d| FormatError::Hdf5 { path: path.into(), object: obj.clone(), detail: d })?
        }
        other => {
            return Err(FormatError::Dtype {
                path: path.into(),
                object: obj,
                expected: "string".into(),
                found: type_name(other),
            })
        }
    };
    if values.len() != 1 {
        return Err(FormatError::Shape {
            path: path.into(),
            object: obj,
            expected: "scalar".into(),
            found: shape_str(&a.shape()),
        });
    }
    Ok(values.swap_remove(0))
}

/// Fixed-length strings have a length only known at run time, which hdf5-metno's typed
/// readers cannot express; read the raw bytes with the attribute's own file type.
fn read_fixed_strings(a: &Attribute, n: usize) -> std::result::Result<Vec<String>, String> {
    use hdf5_sys::h5a::{H5Aget_type, H5Aread};
    use hdf5_sys::h5t::H5Tclose;
    let count = a.size();
    let mut buf = vec![0u8; n * count];
    let id = a.id();
    // SAFETY: `buf` holds count*n bytes, exactly what H5Aread writes for a fixed-length string
    // type of size n over `count` elements; the type id is closed before leaving.
    let status = hdf5::sync::sync(|| unsafe {
        let tid = H5Aget_type(id);
        if tid < 0 {
            return -1;
        }
        let r = H5Aread(id, tid, buf.as_mut_ptr().cast());
        H5Tclose(tid);
        r
    });
    if status < 0 {
        return Err("H5Aread of a fixed-length string failed".into());
    }
    Ok(buf
        .chunks(n.max(1))
        .take(count)
        .map(|c| {
            let end = c.iter().position(|&b| b == 0).unwrap_or(c.len());
            String::from_utf8_lossy(&c[..end]).trim_end_matches(' ').to_string()
        })
        .collect())
}

/// Reads an integer attribute (any int type, or an integral float), scalar or 1-element.
pub(crate) fn read_int_attr(path: &Path, loc: &Location, group: &str, name: &str) -> Result<i64> {
    let obj = attr_obj(group, name);
    let a = attr(path, loc, group, name)?;
    let t = descriptor(path, &obj, a.dtype())?;
    let h5 = |e: hdf5::Error| FormatError::hdf5(path, &obj, e);
    let v: Vec<i64> = match t {
        TypeDescriptor::Integer(_) | TypeDescriptor::Unsigned(_) => a.read_raw::<i64>().map_err(h5)?,
        TypeDescriptor::Float(_) => {
            let f = a.read_raw::<f64>().map_err(h5)?;
            if f.iter().any(|x| x.fract() != 0.0 || !x.is_finite()) {
                return Err(FormatError::bad_value(path, &obj, format!("expected an integer, found {f:?}")));
            }
            f.iter().map(|&x| x as i64).collect()
        }
        other => {
            return Err(FormatError::Dtype {
                path: path.into(),
                object: obj,
                expected: "integer".into(),
                found: type_name(&other),
            })
        }
    };
    if v.len() != 1 {
        return Err(FormatError::Shape {
            path: path.into(),
            object: obj,
            expected: "scalar".into(),
            found: shape_str(&a.shape()),
        });
    }
    Ok(v[0])
}

/// Reads a float-vector attribute (f32/f64/int, any shape, flattened).
pub(crate) fn read_f64s_attr(path: &Path, loc: &Location, group: &str, name: &str) -> Result<Vec<f64>> {
    let obj = attr_obj(group, name);
    let a = attr(path, loc, group, name)?;
    let t = descriptor(path, &obj, a.dtype())?;
    match t {
        TypeDescriptor::Float(_) | TypeDescriptor::Integer(_) | TypeDescriptor::Unsigned(_) => {
            a.read_raw::<f64>().map_err(|e| FormatError::hdf5(path, &obj, e))
        }
        other => Err(FormatError::Dtype {
            path: path.into(),
            object: obj,
            expected: "float array".into(),
            found: type_name(&other),
        }),
    }
}

/// Reads any attribute we know how to represent; `None` for types we do not (compound, ...).
pub(crate) fn read_attr_value(path: &Path, loc: &Location, group: &str, name: &str) -> Result<Option<AttrValue>> {
    let obj = attr_obj(group, name);
    let a = attr(path, loc, group, name)?;
    let t = descriptor(path, &obj, a.dtype())?;
    let scalar = a.size() == 1;
    let h5 = |e: hdf5::Error| FormatError::hdf5(path, &obj, e);
    Ok(match t {
        t if is_string(&t) => Some(AttrValue::Text(read_str_attr(path, loc, group, name)?)),
        TypeDescriptor::Boolean if scalar => Some(AttrValue::Bool(a.read_raw::<bool>().map_err(h5)?[0])),
        TypeDescriptor::Integer(_) | TypeDescriptor::Unsigned(_) if scalar => {
            Some(AttrValue::Int(a.read_raw::<i64>().map_err(h5)?[0]))
        }
        TypeDescriptor::Float(_) if scalar && a.is_scalar() => Some(AttrValue::Float(a.read_raw::<f64>().map_err(h5)?[0])),
        TypeDescriptor::Float(_) | TypeDescriptor::Integer(_) | TypeDescriptor::Unsigned(_) => {
            Some(AttrValue::Floats(a.read_raw::<f64>().map_err(h5)?))
        }
        _ => None,
    })
}

/// Writes a scalar variable-length UTF-8 string attribute (what h5py writes for `str`).
pub(crate) fn write_str_attr(path: &Path, loc: &Location, group: &str, name: &str, value: &str) -> Result<()> {
    let obj = attr_obj(group, name);
    let v: VarLenUnicode = value
        .parse()
        .map_err(|_| FormatError::invalid_input(path, &obj, "string contains a NUL byte"))?;
    loc.new_attr::<VarLenUnicode>()
        .shape(())
        .create(name)
        .and_then(|a| a.write_scalar(&v))
        .map_err(|e| FormatError::hdf5(path, &obj, e))
}

fn write_scalar_attr<T: H5Type>(path: &Path, loc: &Location, group: &str, name: &str, v: &T) -> Result<()> {
    loc.new_attr::<T>()
        .shape(())
        .create(name)
        .and_then(|a| a.write_scalar(v))
        .map_err(|e| FormatError::hdf5(path, &attr_obj(group, name), e))
}

pub(crate) fn write_int_attr(path: &Path, loc: &Location, group: &str, name: &str, v: i64) -> Result<()> {
    write_scalar_attr(path, loc, group, name, &v)
}

pub(crate) fn write_f64s_attr(path: &Path, loc: &Location, group: &str, name: &str, v: &[f64]) -> Result<()> {
    loc.new_attr::<f64>()
        .shape([v.len()])
        .create(name)
        .and_then(|a| a.write_raw(v))
        .map_err(|e| FormatError::hdf5(path, &attr_obj(group, name), e))
}

pub(crate) fn write_attr_value(path: &Path, loc: &Location, group: &str, name: &str, v: &AttrValue) -> Result<()> {
    match v {
        AttrValue::Int(i) => write_int_attr(path, loc, group, name, *i),
        AttrValue::Float(f) => write_scalar_attr(path, loc, group, name, f),
        AttrValue::Bool(b) => write_scalar_attr(path, loc, group, name, b),
        AttrValue::Text(s) => write_str_attr(path, loc, group, name, s),
        AttrValue::Floats(f) => write_f64s_attr(path, loc, group, name, f),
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
pub(crate) fn write_matrix(path: &Path, g: &Group, name: &str, obj: &str, rows: usize, cols: usize, data: &[f64]) -> Result<()> {
    let view = ArrayView2::from_shape((rows, cols), data)
        .map_err(|e| FormatError::invalid_input(path, obj, e.to_string()))?;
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

    #[test]
    fn attr_names_are_h5py_style() {
        assert_eq!(attr_obj("data/demo_3", "init_state"), "data/demo_3.attrs['init_state']");
    }
}
