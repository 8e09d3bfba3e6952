//! Attribute helpers: read string attributes of whatever kind h5py wrote (variable- or
//! fixed-length, ASCII or UTF-8), integers of any width, float vectors and our own extra
//! attributes; write them as h5py writes Python values (vlen UTF-8 `str`, i64, f64). Every
//! failure names the file and `group.attrs['name']`.

use std::path::Path;

use hdf5::types::{TypeDescriptor, VarLenAscii, VarLenUnicode};
use hdf5::{Attribute, H5Type, Location};

use super::error::{shape_str, FormatError, Result};
use super::h5io::{descriptor, type_name};
use super::layout::AttrValue;

/// `group.attrs['name']`, h5py-style, as an object name in messages.
pub(crate) fn attr_obj(group: &str, name: &str) -> String {
    format!("{group}.attrs['{name}']")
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
        TypeDescriptor::FixedAscii(n) | TypeDescriptor::FixedUnicode(n) => read_fixed_strings(&a, *n)
            .map_err(|d| FormatError::Hdf5 { path: path.into(), object: obj.clone(), detail: d })?,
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
        TypeDescriptor::Float(_) if scalar && a.is_scalar() => {
            Some(AttrValue::Float(a.read_raw::<f64>().map_err(h5)?[0]))
        }
        TypeDescriptor::Float(_) | TypeDescriptor::Integer(_) | TypeDescriptor::Unsigned(_) => {
            Some(AttrValue::Floats(a.read_raw::<f64>().map_err(h5)?))
        }
        _ => None,
    })
}

/// Writes a scalar variable-length UTF-8 string attribute (what h5py writes for `str`).
pub(crate) fn write_str_attr(path: &Path, loc: &Location, group: &str, name: &str, value: &str) -> Result<()> {
    let obj = attr_obj(group, name);
    let v: VarLenUnicode =
        value.parse().map_err(|_| FormatError::invalid_input(path, &obj, "string contains a NUL byte"))?;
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn attr_names_are_h5py_style() {
        assert_eq!(attr_obj("data/demo_3", "init_state"), "data/demo_3.attrs['init_state']");
    }
}
