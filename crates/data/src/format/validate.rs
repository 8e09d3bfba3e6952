//! `validate`: full structural and numeric check of one LIBERO-layout file, returning a
//! `Report` (what `vla inspect FILE...` prints) or the first problem found.
//!
//! Checked: the header attributes parse; every demo has every required dataset with the right
//! rank, fixed dimensions and dtype (actions `[T,7]`, images `[T,H,W,3]` u8, ...); T agrees
//! across a demo's datasets and with `num_samples`; float datasets and `init_state` hold no
//! NaN/inf; `init_state` has the width of `states`; `model_file` is present (except in a demo
//! marked `sim_state_absent`, `absent.rs`, which has none of them); frame sizes agree
//! across demos; `num_demos` / `total` agree with the groups. Images are shape-checked only,
//! never decompressed, so validating a file costs about one read of its small arrays.

use std::fmt;
use std::path::{Path, PathBuf};

use super::attrs;
use super::error::{FormatError, Result};
use super::h5io;
use super::layout::{names, ImageConvention};
use super::reader::DatasetReader;
use super::schema::{self, Kind};

/// Summary of a valid file.
#[derive(Debug, Clone, PartialEq)]
pub struct Report {
    pub path: PathBuf,
    pub instruction: String,
    pub problem_name: Option<String>,
    pub num_demos: usize,
    pub total_frames: usize,
    /// (H, W) of agentview frames.
    pub image_size: (usize, usize),
    /// (H, W) of eye-in-hand frames, when every demo has them.
    pub wrist_size: Option<(usize, usize)>,
    pub image_convention: ImageConvention,
    /// T of each demo, in numeric demo order.
    pub demo_lens: Vec<usize>,
}

impl fmt::Display for Report {
    /// One line: `path  "instruction"  N demos  F frames  HxW`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{}  \"{}\"  {} demos  {} frames  {}x{}",
            self.path.display(),
            self.instruction,
            self.num_demos,
            self.total_frames,
            self.image_size.0,
            self.image_size.1
        )?;
        if let Some((h, w)) = self.wrist_size {
            write!(f, " (+wrist {h}x{w})")?;
        }
        Ok(())
    }
}

/// Validates `path` completely; see the module docs.
pub fn validate(path: impl AsRef<Path>) -> Result<Report> {
    let path = path.as_ref();
    let r = DatasetReader::open(path)?;
    if r.num_demos() == 0 {
        return Err(FormatError::inconsistent(path, names::DATA, "contains no demo_<i> groups"));
    }
    let file = h5io::open_file(path)?;
    let data = h5io::group(path, &file, names::DATA, names::DATA)?;

    let num_demos = attrs::read_int_attr(path, &data, names::DATA, names::NUM_DEMOS)?;
    if num_demos != r.num_demos() as i64 {
        return Err(FormatError::inconsistent(
            path,
            &attrs::attr_obj(names::DATA, names::NUM_DEMOS),
            format!("says {num_demos} but the file has {} demo_<i> groups", r.num_demos()),
        ));
    }

    let mut demo_lens = Vec::with_capacity(r.num_demos());
    let image_size = r.image_size(0)?;
    let mut wrist_size = r.wrist_size(0)?;
    for (i, name) in r.demo_names().into_iter().enumerate() {
        let gname = format!("{}/{name}", names::DATA);
        let g = h5io::group(path, &data, name, &gname)?;
        let t = r.demo_len(i)?;
        check_demo(path, &g, &gname, t)?;
        if r.image_size(i)? != image_size {
            return Err(FormatError::inconsistent(
                path,
                &format!("{gname}/{}", names::AGENTVIEW),
                format!("frames are {:?} but demo 0's are {image_size:?}", r.image_size(i)?),
            ));
        }
        match (r.wrist_size(i)?, wrist_size) {
            (Some(a), Some(b)) if a != b => {
                return Err(FormatError::inconsistent(
                    path,
                    &format!("{gname}/{}", names::EYE_IN_HAND),
                    format!("frames are {a:?} but demo 0's are {b:?}"),
                ))
            }
            (None, _) => wrist_size = None,
            _ => {}
        }
        demo_lens.push(t);
    }

    let total_frames: usize = demo_lens.iter().sum();
    let total = attrs::read_int_attr(path, &data, names::DATA, names::TOTAL)?;
    if total != total_frames as i64 {
        return Err(FormatError::inconsistent(
            path,
            &attrs::attr_obj(names::DATA, names::TOTAL),
            format!("says {total} but the demos hold {total_frames} frames"),
        ));
    }

    let h = r.header();
    Ok(Report {
        path: path.to_path_buf(),
        instruction: h.language_instruction().unwrap_or_default().to_string(),
        problem_name: h.problem_name().map(str::to_string),
        num_demos: r.num_demos(),
        total_frames,
        image_size,
        wrist_size,
        image_convention: h.image_convention,
        demo_lens,
    })
}

/// All datasets and attributes of one demo group with T steps.
fn check_demo(path: &Path, g: &hdf5::Group, gname: &str, t: usize) -> Result<()> {
    let mut state_dim = 0;
    // A demo without simulator state (absent.rs) has neither those datasets nor the attributes.
    let absent =
        g.attr_names().map_err(|e| FormatError::hdf5(path, gname, e))?.iter().any(|n| n == names::SIM_STATE_ABSENT);
    for spec in &schema::ALL {
        if absent && super::absent::ABSENT_FIELDS.contains(&spec.name) {
            continue;
        }
        let Some(c) = schema::check(path, g, gname, spec, Some(t))? else { continue };
        if spec.name == names::STATES {
            state_dim = c.shape[1];
        }
        if spec.kind == Kind::Float {
            let values = h5io::read_all::<f64>(path, &c.ds, &c.obj)?;
            let cols: usize = c.shape[1..].iter().product::<usize>().max(1);
            if let Some(k) = values.iter().position(|v| !v.is_finite()) {
                return Err(FormatError::NonFinite {
                    path: path.into(),
                    object: c.obj,
                    value: values[k],
                    at: format!("row {}, column {}", k / cols, k % cols),
                });
            }
        }
    }

    let num_samples = attrs::read_int_attr(path, g, gname, names::NUM_SAMPLES)?;
    if num_samples != t as i64 {
        return Err(FormatError::inconsistent(
            path,
            &attrs::attr_obj(gname, names::NUM_SAMPLES),
            format!("says {num_samples} but {gname}/actions has {t} steps"),
        ));
    }
    if absent {
        return Ok(());
    }
    let init = attrs::read_f64s_attr(path, g, gname, names::INIT_STATE)?;
    let init_obj = attrs::attr_obj(gname, names::INIT_STATE);
    if init.len() != state_dim {
        return Err(FormatError::Shape {
            path: path.into(),
            object: init_obj,
            expected: format!("[D] with D={state_dim} (width of {gname}/states)"),
            found: format!("[{}]", init.len()),
        });
    }
    if let Some(k) = init.iter().position(|v| !v.is_finite()) {
        return Err(FormatError::NonFinite {
            path: path.into(),
            object: init_obj,
            value: init[k],
            at: format!("index {k}"),
        });
    }
    attrs::read_str_attr(path, g, gname, names::MODEL_FILE)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn report_line() {
        let r = Report {
            path: PathBuf::from("/d/task.hdf5"),
            instruction: "put the bowl on the plate".into(),
            problem_name: None,
            num_demos: 50,
            total_frames: 7000,
            image_size: (128, 128),
            wrist_size: None,
            image_convention: ImageConvention::OpenGl,
            demo_lens: vec![],
        };
        assert_eq!(r.to_string(), "/d/task.hdf5  \"put the bowl on the plate\"  50 demos  7000 frames  128x128");
        let r = Report { wrist_size: Some((64, 64)), ..r };
        assert!(r.to_string().ends_with("128x128 (+wrist 64x64)"));
    }

    #[test]
    fn missing_file_is_io_error() {
        let e = validate("/nonexistent/dir/x.hdf5").unwrap_err();
        assert!(matches!(e, FormatError::Io { .. }), "{e}");
        assert!(e.to_string().contains("/nonexistent/dir/x.hdf5"));
    }
}
