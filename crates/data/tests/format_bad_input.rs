//! Bad input gives the right `FormatError`, naming the file and the object, never a panic:
//! truncated / non-HDF5 files, missing datasets and attributes, wrong ranks, dtypes and step
//! counts, NaN, and counts that disagree with the groups.

mod format_support;

use std::path::{Path, PathBuf};

use data::format::{validate, DatasetReader, DatasetWriter, FormatError, ImageConvention};
use format_support::*;

/// A valid two-demo file (T = 4, 5), 8x6 frames.
fn good_file(dir: &Path) -> PathBuf {
    let path = dir.join("task.hdf5");
    let mut w = DatasetWriter::create(&path, &header(ImageConvention::OpenCv)).unwrap();
    for d in 0..2 {
        w.add_demo(&make_demo(d, 4 + d, 8, 6, false)).unwrap();
    }
    w.finish().unwrap();
    validate(&path).unwrap();
    path
}

fn mutate(path: &Path, f: impl FnOnce(&hdf5::File)) {
    let file = hdf5::File::open_rw(path).unwrap();
    f(&file);
    file.close().unwrap();
}

fn err(path: &Path) -> (FormatError, String) {
    let e = validate(path).unwrap_err();
    let s = e.to_string();
    assert!(s.contains(&path.display().to_string()), "message does not name the file: {s}");
    assert_eq!(e.path(), path);
    (e, s)
}

#[test]
fn truncated_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = good_file(dir.path());
    let len = std::fs::metadata(&path).unwrap().len();
    for keep in [len / 2, 1000, 10, 0] {
        let f = std::fs::OpenOptions::new().write(true).open(&path).unwrap();
        f.set_len(keep).unwrap();
        drop(f);
        let (e, s) = err(&path);
        assert!(matches!(e, FormatError::NotHdf5 { .. }), "kept {keep} bytes: {s}");
        assert!(s.contains("not a readable HDF5 file"), "{s}");
        assert!(DatasetReader::open(&path).is_err());
    }
}

#[test]
fn not_hdf5_and_missing_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("notes.hdf5");
    std::fs::write(&path, "this is a text file, not HDF5\n".repeat(100)).unwrap();
    let (e, _) = err(&path);
    assert!(matches!(e, FormatError::NotHdf5 { .. }));
    let (e, _) = err(&dir.path().join("absent.hdf5"));
    assert!(matches!(e, FormatError::Io { .. }));
    let (e, _) = err(dir.path());
    assert!(matches!(e, FormatError::NotHdf5 { .. }), "a directory");
}

#[test]
fn missing_actions() {
    let dir = tempfile::tempdir().unwrap();
    let path = good_file(dir.path());
    mutate(&path, |f| f.group("data/demo_1").unwrap().unlink("actions").unwrap());
    let (e, s) = err(&path);
    assert!(matches!(e, FormatError::Missing { kind: "dataset", .. }), "{s}");
    assert!(s.starts_with("data/demo_1/actions in "), "{s}");
    assert!(s.ends_with("missing required dataset"), "{s}");
}

#[test]
fn missing_obs_group_and_data_group() {
    let dir = tempfile::tempdir().unwrap();
    let path = good_file(dir.path());
    mutate(&path, |f| f.group("data/demo_0").unwrap().unlink("obs").unwrap());
    let (_, s) = err(&path);
    assert!(s.starts_with("data/demo_0/obs/agentview_rgb in ") && s.contains("missing"), "{s}");

    let path = good_file(dir.path());
    mutate(&path, |f| f.unlink("data").unwrap());
    let (e, s) = err(&path);
    assert!(matches!(e, FormatError::Missing { kind: "group", .. }) && s.starts_with("data in "), "{s}");
}

#[test]
fn images_of_the_wrong_rank() {
    let dir = tempfile::tempdir().unwrap();
    let path = good_file(dir.path());
    mutate(&path, |f| {
        let obs = f.group("data/demo_0/obs").unwrap();
        obs.unlink("agentview_rgb").unwrap();
        obs.new_dataset::<u8>().shape([4, 8, 18]).create("agentview_rgb").unwrap();
    });
    let (e, s) = err(&path);
    assert!(matches!(e, FormatError::Shape { .. }), "{s}");
    assert!(s.starts_with("data/demo_0/obs/agentview_rgb in "), "{s}");
    assert!(s.ends_with("expected shape [T,H,W,3], found [4,8,18]"), "{s}");
    // the reader refuses it at open, too
    assert!(matches!(DatasetReader::open(&path).err().unwrap(), FormatError::Shape { .. }));
}

#[test]
fn actions_of_the_wrong_width_and_dtype() {
    let dir = tempfile::tempdir().unwrap();
    let path = good_file(dir.path());
    mutate(&path, |f| {
        let g = f.group("data/demo_1").unwrap();
        g.unlink("actions").unwrap();
        g.new_dataset::<f64>().shape([5, 6]).create("actions").unwrap();
    });
    let (_, s) = err(&path);
    assert!(s.starts_with("data/demo_1/actions in ") && s.ends_with("expected shape [T,7], found [5,6]"), "{s}");

    mutate(&path, |f| {
        let g = f.group("data/demo_1").unwrap();
        g.unlink("actions").unwrap();
        g.new_dataset::<i32>().shape([5, 7]).create("actions").unwrap();
    });
    let (e, s) = err(&path);
    assert!(matches!(e, FormatError::Dtype { .. }) && s.ends_with("expected dtype f32 or f64, found i32"), "{s}");
}

#[test]
fn nan_in_actions() {
    let dir = tempfile::tempdir().unwrap();
    let path = good_file(dir.path());
    mutate(&path, |f| {
        let ds = f.dataset("data/demo_1/actions").unwrap();
        let mut a: Vec<f64> = ds.read_raw().unwrap();
        a[2 * 7 + 3] = f64::NAN;
        ds.write_raw(&a).unwrap();
    });
    // random access still works (the reader does not scan values) ...
    assert!(DatasetReader::open(&path).unwrap().actions(1).unwrap()[2][3].is_nan());
    // ... validation does
    let (e, s) = err(&path);
    assert!(matches!(e, FormatError::NonFinite { .. }), "{s}");
    assert!(s.starts_with("data/demo_1/actions in ") && s.ends_with("non-finite value NaN at row 2, column 3"), "{s}");
}

#[test]
fn inf_in_init_state_and_wrong_init_width() {
    let dir = tempfile::tempdir().unwrap();
    let path = good_file(dir.path());
    mutate(&path, |f| {
        let g = f.group("data/demo_0").unwrap();
        g.delete_attr("init_state").unwrap();
        let mut v = vec![0.0f64; STATE_DIM];
        v[5] = f64::INFINITY;
        g.new_attr::<f64>().shape([STATE_DIM]).create("init_state").unwrap().write_raw(&v).unwrap();
    });
    let (_, s) = err(&path);
    assert!(
        s.starts_with("data/demo_0.attrs['init_state'] in ") && s.ends_with("non-finite value inf at index 5"),
        "{s}"
    );

    mutate(&path, |f| {
        let g = f.group("data/demo_0").unwrap();
        g.delete_attr("init_state").unwrap();
        g.new_attr::<f64>().shape([3]).create("init_state").unwrap().write_raw(&[0.0, 1.0, 2.0]).unwrap();
    });
    let (e, s) = err(&path);
    assert!(matches!(e, FormatError::Shape { .. }) && s.contains("found [3]"), "{s}");
}

#[test]
fn num_demos_disagreeing_with_groups() {
    let dir = tempfile::tempdir().unwrap();
    let path = good_file(dir.path());
    mutate(&path, |f| {
        let d = f.group("data").unwrap();
        d.delete_attr("num_demos").unwrap();
        d.new_attr::<i64>().shape(()).create("num_demos").unwrap().write_scalar(&5i64).unwrap();
    });
    let (e, s) = err(&path);
    assert!(matches!(e, FormatError::Inconsistent { .. }), "{s}");
    assert!(
        s.starts_with("data.attrs['num_demos'] in ") && s.ends_with("says 5 but the file has 2 demo_<i> groups"),
        "{s}"
    );
}

#[test]
fn total_and_num_samples_disagreeing() {
    let dir = tempfile::tempdir().unwrap();
    let path = good_file(dir.path());
    mutate(&path, |f| {
        let g = f.group("data/demo_1").unwrap();
        g.delete_attr("num_samples").unwrap();
        g.new_attr::<i64>().shape(()).create("num_samples").unwrap().write_scalar(&4i64).unwrap();
    });
    let (_, s) = err(&path);
    assert!(s.starts_with("data/demo_1.attrs['num_samples'] in ") && s.contains("says 4"), "{s}");

    let path = good_file(dir.path());
    mutate(&path, |f| {
        let d = f.group("data").unwrap();
        d.delete_attr("total").unwrap();
        d.new_attr::<i64>().shape(()).create("total").unwrap().write_scalar(&8i64).unwrap();
    });
    let (_, s) = err(&path);
    assert!(s.starts_with("data.attrs['total'] in ") && s.ends_with("says 8 but the demos hold 9 frames"), "{s}");
}

#[test]
fn step_count_mismatch_inside_a_demo() {
    let dir = tempfile::tempdir().unwrap();
    let path = good_file(dir.path());
    mutate(&path, |f| {
        let g = f.group("data/demo_0").unwrap();
        g.unlink("dones").unwrap();
        g.new_dataset::<u8>().shape([3]).create("dones").unwrap();
    });
    let (e, s) = err(&path);
    assert!(matches!(e, FormatError::Inconsistent { .. }), "{s}");
    assert!(s.starts_with("data/demo_0/dones in ") && s.ends_with("has 3 steps but data/demo_0/actions has 4"), "{s}");
}

#[test]
fn bad_header_attributes() {
    let dir = tempfile::tempdir().unwrap();
    let path = good_file(dir.path());
    mutate(&path, |f| f.group("data").unwrap().delete_attr("problem_info").unwrap());
    let (e, s) = err(&path);
    assert!(matches!(e, FormatError::Missing { kind: "attribute", .. }), "{s}");
    assert!(s.starts_with("data.attrs['problem_info'] in "), "{s}");

    let set = |name: &'static str, value: &'static str| {
        let path = good_file(dir.path());
        mutate(&path, |f| {
            let d = f.group("data").unwrap();
            d.delete_attr(name).unwrap();
            let v: hdf5::types::VarLenUnicode = value.parse().unwrap();
            d.new_attr::<hdf5::types::VarLenUnicode>().shape(()).create(name).unwrap().write_scalar(&v).unwrap();
        });
        err(&path)
    };
    let (e, s) = set("macros_image_convention", "upside-down");
    assert!(
        matches!(e, FormatError::BadValue { .. }) && s.contains("expected 'opengl' or 'opencv', found 'upside-down'"),
        "{s}"
    );
    let (_, s) = set("problem_info", "{not json");
    assert!(s.starts_with("data.attrs['problem_info'] in ") && s.contains("not valid JSON"), "{s}");
    let (_, s) = set("problem_info", "{\"problem_name\": \"x\"}");
    assert!(s.contains("language_instruction"), "{s}");
    let (_, s) = set("env_args", "[1, 2");
    assert!(s.starts_with("data.attrs['env_args'] in "), "{s}");
}

#[test]
fn empty_file_without_demos() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("empty.hdf5");
    DatasetWriter::create(&path, &header(ImageConvention::OpenCv)).unwrap().finish().unwrap();
    assert_eq!(DatasetReader::open(&path).unwrap().num_demos(), 0);
    let (_, s) = err(&path);
    assert!(s.ends_with("contains no demo_<i> groups"), "{s}");
}

#[test]
fn corrupt_image_chunk_is_an_error_naming_the_dataset() {
    let dir = tempfile::tempdir().unwrap();
    let path = good_file(dir.path());
    let (addr, size) = {
        let f = hdf5::File::open(&path).unwrap();
        let ds = f.dataset("data/demo_0/obs/agentview_rgb").unwrap();
        let c = ds.chunk_info(2).unwrap();
        (c.addr, c.size as usize)
    };
    let mut bytes = std::fs::read(&path).unwrap();
    for b in &mut bytes[addr as usize + 2..addr as usize + size] {
        *b ^= 0x5a;
    }
    std::fs::write(&path, &bytes).unwrap();
    let r = DatasetReader::open(&path).unwrap();
    assert_eq!(r.frame_access(0).unwrap(), "deflate-chunks");
    // the other frames still read; the damaged one is an error, not garbage
    assert!(r.frame(0, 0).is_ok() && r.frame(0, 3).is_ok());
    let s = r.frame(0, 2).unwrap_err().to_string();
    assert!(s.contains(&path.display().to_string()) && s.contains("data/demo_0/obs/agentview_rgb"), "{s}");
    assert!(s.contains("frame 2"), "{s}");
}
