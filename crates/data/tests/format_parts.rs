//! Resumable part files: parts are written atomically, a stray `.tmp` (a killed write) is
//! ignored and replaced, a rerun skips finished parts, and `merge_parts` assembles the full
//! per-task file in index order, converting the image convention when the output asks.

mod format_support;

use data::format::{merge_parts, tmp_path, validate, DatasetReader, FormatError, ImageConvention, PartDir};
use format_support::*;

#[test]
fn parts_resume_and_merge() {
    let dir = tempfile::tempdir().unwrap();
    let parts = PartDir::create(dir.path().join("parts/task_a")).unwrap();
    let h = header(ImageConvention::OpenCv);
    assert_eq!(parts.finished().unwrap(), Vec::<usize>::new());

    // first run: demos 0, 1, 3 finish; the write of 2 is killed mid-way (a stray .tmp)
    for i in [0, 1, 3] {
        let p = parts.write(i, &h, &make_demo(i, 4 + i, 8, 6, true)).unwrap();
        assert_eq!(p, parts.part_path(i));
    }
    std::fs::write(tmp_path(&parts.part_path(2)), b"killed during write").unwrap();
    std::fs::write(parts.dir().join("README.txt"), b"not a part").unwrap();
    assert_eq!(parts.finished().unwrap(), vec![0, 1, 3]);
    assert!(!parts.is_finished(2));
    assert!(parts.is_finished(3));
    assert_eq!(parts.read(3).unwrap(), make_demo(3, 7, 8, 6, true));
    assert_eq!(validate(parts.part_path(1)).unwrap().num_demos, 1);

    // rerun: generate only what is missing; the stray tmp is replaced by the real part
    let todo: Vec<usize> = (0..5).filter(|&i| !parts.is_finished(i)).collect();
    assert_eq!(todo, vec![2, 4]);
    for i in todo {
        parts.write(i, &h, &make_demo(i, 4 + i, 8, 6, true)).unwrap();
    }
    assert!(!tmp_path(&parts.part_path(2)).exists());
    assert_eq!(parts.finished().unwrap(), vec![0, 1, 2, 3, 4]);

    for out_conv in [ImageConvention::OpenCv, ImageConvention::OpenGl] {
        let out = dir.path().join(format!("task_a_{}.hdf5", out_conv.as_str()));
        let s = merge_parts(parts.dir(), &header(out_conv), &out).unwrap();
        assert_eq!((s.demos, s.frames, s.parts.clone()), (5, 4 + 5 + 6 + 7 + 8, vec![0, 1, 2, 3, 4]));
        assert_eq!(s.path, out);
        assert!(!tmp_path(&out).exists());
        let rep = validate(&out).unwrap();
        assert_eq!((rep.num_demos, rep.total_frames, rep.image_convention), (5, 30, out_conv));
        let f = hdf5::File::open(&out).unwrap();
        let av = f.dataset("data/demo_4/obs/agentview_rgb").unwrap();
        assert_eq!(av.chunk(), Some(vec![1, 8, 6, 3]), "frames stay chunked per frame");
        assert!(!av.filters().is_empty(), "frames stay compressed");
        drop((av, f));
        let r = DatasetReader::open(&out).unwrap();
        for i in 0..5 {
            assert_eq!(r.read_demo(i).unwrap(), make_demo(i, 4 + i, 8, 6, true), "{out_conv:?} demo {i}");
        }
    }
}

#[test]
fn merge_renumbers_gaps_in_index_order() {
    let dir = tempfile::tempdir().unwrap();
    let parts = PartDir::create(dir.path().join("p")).unwrap();
    let h = header(ImageConvention::OpenCv);
    for i in [12, 3, 7] {
        parts.write(i, &h, &make_demo(i, 3, 8, 6, false)).unwrap();
    }
    let out = dir.path().join("merged.hdf5");
    let s = merge_parts(parts.dir(), &h, &out).unwrap();
    assert_eq!(s.parts, vec![3, 7, 12]);
    let r = DatasetReader::open(&out).unwrap();
    assert_eq!(r.demo_names(), vec!["demo_0", "demo_1", "demo_2"]);
    assert_eq!(r.demo_extra(2).unwrap()["source_seed"], data::format::AttrValue::Int(1012));
}

#[test]
fn a_merged_file_unpacks_into_parts_that_merge_back_with_more_demos() {
    let dir = tempfile::tempdir().unwrap();
    let h = header(ImageConvention::OpenCv);
    let first = PartDir::create(dir.path().join("first")).unwrap();
    for i in 0..2 {
        first.write(i, &h, &make_demo(i, 3 + i, 8, 6, true)).unwrap();
    }
    let file = dir.path().join("task.hdf5");
    merge_parts(first.dir(), &h, &file).unwrap();
    // Unpack demos 0 and 1 of the merged file, add demo 2, merge again.
    let grown = PartDir::create(dir.path().join("grown")).unwrap();
    let r = DatasetReader::open(&file).unwrap();
    for i in 0..2 {
        assert_eq!(grown.write_copy(i, &r, i).unwrap(), grown.part_path(i));
    }
    drop(r);
    grown.write(2, &h, &make_demo(2, 5, 8, 6, true)).unwrap();
    assert_eq!(grown.read(1).unwrap(), make_demo(1, 4, 8, 6, true), "a copied part reads back as the demo");
    let out = dir.path().join("task3.hdf5");
    merge_parts(grown.dir(), &h, &out).unwrap();
    assert_eq!(validate(&out).unwrap().num_demos, 3);
    let r = DatasetReader::open(&out).unwrap();
    for i in 0..3 {
        assert_eq!(r.read_demo(i).unwrap(), make_demo(i, 3 + i, 8, 6, true), "demo {i}");
    }
    // A part copied from an OpenGL-convention file keeps the convention and reads back upright.
    let gl = dir.path().join("task_gl.hdf5");
    merge_parts(first.dir(), &header(ImageConvention::OpenGl), &gl).unwrap();
    let r = DatasetReader::open(&gl).unwrap();
    let p = grown.write_copy(7, &r, 1).unwrap();
    let part = DatasetReader::open(&p).unwrap();
    assert_eq!(part.header().image_convention, ImageConvention::OpenGl);
    assert_eq!(part.read_demo(0).unwrap(), make_demo(1, 4, 8, 6, true));
    assert_eq!(part.demo_extra(0).unwrap()["source_seed"], data::format::AttrValue::Int(1001));
}

#[test]
fn stale_tmp_files_can_be_removed() {
    let dir = tempfile::tempdir().unwrap();
    let parts = PartDir::create(dir.path()).unwrap();
    std::fs::write(tmp_path(&parts.part_path(5)), b"x").unwrap();
    std::fs::write(tmp_path(&parts.part_path(6)), b"x").unwrap();
    std::fs::write(dir.path().join("keep.tmp"), b"x").unwrap();
    assert_eq!(parts.remove_stale_tmp().unwrap(), 2);
    assert!(dir.path().join("keep.tmp").exists());
}

#[test]
fn merge_refuses_empty_dirs_and_other_tasks_and_keeps_old_output() {
    let dir = tempfile::tempdir().unwrap();
    let parts = PartDir::create(dir.path().join("p")).unwrap();
    let h = header(ImageConvention::OpenCv);
    let out = dir.path().join("out.hdf5");
    let e = merge_parts(parts.dir(), &h, &out).unwrap_err();
    assert!(matches!(e, FormatError::InvalidInput { .. }) && e.to_string().contains("no finished parts"), "{e}");

    parts.write(0, &h, &make_demo(0, 3, 8, 6, false)).unwrap();
    merge_parts(parts.dir(), &h, &out).unwrap();

    let mut other = header(ImageConvention::OpenCv);
    other.problem_info = data::format::DatasetHeader::libero_problem_info("p", "open the drawer");
    parts.write(1, &other, &make_demo(1, 3, 8, 6, false)).unwrap();
    let e = merge_parts(parts.dir(), &h, &out).unwrap_err().to_string();
    assert!(e.contains("demo_000001.hdf5") && e.contains("open the drawer"), "{e}");
    // the failed merge left the earlier output alone and no tmp behind
    assert_eq!(validate(&out).unwrap().num_demos, 1);
    assert!(!tmp_path(&out).exists());

    // a corrupt part is reported by name
    std::fs::write(parts.part_path(1), b"garbage").unwrap();
    let e = merge_parts(parts.dir(), &h, &out).unwrap_err();
    assert!(matches!(e, FormatError::NotHdf5 { .. }) && e.path() == parts.part_path(1), "{e}");
}
