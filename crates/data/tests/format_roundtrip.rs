//! Round trip through DatasetWriter / DatasetReader in both image conventions, numeric demo
//! order past demo_9, single-frame reads, and the writer's atomic-replace contract.

mod format_support;

use data::format::{tmp_path, validate, DatasetReader, DatasetWriter, ImageConvention};
use format_support::*;

fn write_file(path: &std::path::Path, conv: ImageConvention, n: usize, wrist: bool) -> Vec<data::format::Demo> {
    let demos: Vec<_> = (0..n).map(|d| make_demo(d, 4 + d, 8, 6, wrist)).collect();
    let mut w = DatasetWriter::create(path, &header(conv)).unwrap();
    for (d, demo) in demos.iter().enumerate() {
        assert_eq!(w.add_demo(demo).unwrap(), d);
    }
    assert_eq!(w.finish().unwrap(), path);
    demos
}

#[test]
fn round_trip_both_conventions() {
    for conv in [ImageConvention::OpenCv, ImageConvention::OpenGl] {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("task.hdf5");
        let demos = write_file(&path, conv, 3, true);
        assert!(!tmp_path(&path).exists(), "tmp file left behind");

        let r = DatasetReader::open(&path).unwrap();
        assert_eq!(r.header(), &header(conv));
        assert_eq!(r.num_demos(), 3);
        assert_eq!(r.total_frames(), 4 + 5 + 6);
        for (i, demo) in demos.iter().enumerate() {
            assert_eq!(r.demo_len(i).unwrap(), demo.len());
            assert_eq!(r.image_size(i).unwrap(), (8, 6));
            // everything, frames upright whatever the convention
            assert_eq!(&r.read_demo(i).unwrap(), demo, "demo {i} ({conv:?})");
            // random access, outside libhdf5 (our one-frame gzip chunks)
            assert_eq!(r.frame_access(i).unwrap(), "deflate-chunks");
            for t in 0..demo.len() {
                assert_eq!(r.frame(i, t).unwrap(), demo.agentview[t]);
                assert_eq!(r.wrist_frame(i, t).unwrap().as_ref(), Some(&demo.eye_in_hand.as_ref().unwrap()[t]));
            }
            let acts = r.actions(i).unwrap();
            for (t, a) in acts.iter().enumerate() {
                for (j, v) in a.iter().enumerate() {
                    assert_eq!(*v, action(i, t, j) as f32);
                }
            }
            let p = r.proprio(i).unwrap();
            assert_eq!(p.ee_states[1][5], prop(i, 1, 5, 6.0) as f32);
            assert_eq!(p.gripper_states.len(), demo.len());
            assert_eq!(p.joint_states[0][6], prop(i, 0, 6, 7.0) as f32);
            assert_eq!(r.init_state(i).unwrap(), demo.init_state);
            assert_eq!(r.states(i).unwrap(), demo.states);
            assert_eq!(r.demo_extra(i).unwrap(), demo.extra);
        }
        let rep = validate(&path).unwrap();
        assert_eq!(rep.num_demos, 3);
        assert_eq!(rep.total_frames, 15);
        assert_eq!(rep.image_size, (8, 6));
        assert_eq!(rep.wrist_size, Some((8, 6)));
        assert_eq!(rep.instruction, INSTRUCTION);
        assert_eq!(rep.image_convention, conv);
        assert_eq!(rep.demo_lens, vec![4, 5, 6]);
    }
}

#[test]
fn opengl_file_stores_frames_rotated() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("gl.hdf5");
    let demos = write_file(&path, ImageConvention::OpenGl, 1, false);
    let f = hdf5::File::open(&path).unwrap();
    let raw: Vec<u8> = f.dataset("data/demo_0/obs/agentview_rgb").unwrap().read_raw().unwrap();
    let mut first = demos[0].agentview[0].clone();
    first.rotate_180();
    assert_eq!(&raw[..8 * 6 * 3], &first.data[..]);
    assert_ne!(first, demos[0].agentview[0]);
}

#[test]
fn demos_are_listed_in_numeric_order() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("many.hdf5");
    write_file(&path, ImageConvention::OpenCv, 12, false);
    let r = DatasetReader::open(&path).unwrap();
    let expected: Vec<String> = (0..12).map(|i| format!("demo_{i}")).collect();
    assert_eq!(r.demo_names(), expected);
    assert_eq!(r.demo_len(10).unwrap(), 14);
    assert_eq!(
        r.frame(10, 3).unwrap().pixel(2, 1),
        [pixel(10, 3, 2, 1, 0), pixel(10, 3, 2, 1, 1), pixel(10, 3, 2, 1, 2)]
    );
    assert_eq!(r.wrist_frame(0, 0).unwrap(), None);
}

#[test]
fn out_of_range_indices_are_errors() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("t.hdf5");
    write_file(&path, ImageConvention::OpenCv, 2, false);
    let r = DatasetReader::open(&path).unwrap();
    let e = r.frame(0, 4).unwrap_err().to_string();
    assert!(e.contains("data/demo_0/obs/agentview_rgb") && e.contains("index 4 out of range (len 4)"), "{e}");
    let e = r.actions(2).unwrap_err().to_string();
    assert!(e.contains("index 2 out of range (len 2)") && e.contains("t.hdf5"), "{e}");
}

#[test]
fn existing_file_survives_until_finish_and_dropped_writer_cleans_up() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("task.hdf5");
    write_file(&path, ImageConvention::OpenCv, 2, false);

    // A second writer: the old file stays readable and intact while the new one is written.
    let mut w = DatasetWriter::create(&path, &header(ImageConvention::OpenCv)).unwrap();
    w.add_demo(&make_demo(7, 9, 8, 6, false)).unwrap();
    assert!(tmp_path(&path).exists());
    assert_eq!(DatasetReader::open(&path).unwrap().num_demos(), 2);
    drop(w); // abandoned (e.g. an error mid-way): tmp removed, old file untouched
    assert!(!tmp_path(&path).exists());
    assert_eq!(validate(&path).unwrap().num_demos, 2);

    // A finished writer replaces it.
    let mut w = DatasetWriter::create(&path, &header(ImageConvention::OpenCv)).unwrap();
    w.add_demo(&make_demo(7, 9, 8, 6, false)).unwrap();
    w.finish().unwrap();
    let rep = validate(&path).unwrap();
    assert_eq!((rep.num_demos, rep.total_frames), (1, 9));
}

#[test]
fn stale_tmp_from_a_killed_run_is_replaced() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("task.hdf5");
    std::fs::write(tmp_path(&path), b"half a file").unwrap();
    write_file(&path, ImageConvention::OpenCv, 1, false);
    assert!(!tmp_path(&path).exists());
    assert_eq!(validate(&path).unwrap().num_demos, 1);
}

#[test]
fn writer_refuses_bad_demos_naming_file_and_group() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad.hdf5");
    let mut w = DatasetWriter::create(&path, &header(ImageConvention::OpenCv)).unwrap();
    w.add_demo(&make_demo(0, 4, 8, 6, false)).unwrap();
    let mut d = make_demo(1, 4, 8, 6, false);
    d.actions[2][3] = f64::NAN;
    let e = w.add_demo(&d).unwrap_err().to_string();
    assert!(e.contains("data/demo_1") && e.contains("bad.hdf5") && e.contains("non-finite"), "{e}");
    // frame size differing from the first demo
    let e = w.add_demo(&make_demo(1, 4, 6, 6, false)).unwrap_err().to_string();
    assert!(e.contains("frame sizes"), "{e}");
    // the good demo is still there
    w.finish().unwrap();
    assert_eq!(validate(&path).unwrap().num_demos, 1);

    let mut h = header(ImageConvention::OpenCv);
    h.problem_info = serde_json::json!({"problem_name": "x"});
    let e = DatasetWriter::create(dir.path().join("h.hdf5"), &h).err().unwrap().to_string();
    assert!(e.contains("language_instruction") && e.contains("h.hdf5"), "{e}");
}

#[test]
fn reader_is_usable_from_rayon_threads() {
    use rayon::prelude::*;
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("par.hdf5");
    let demos = write_file(&path, ImageConvention::OpenGl, 3, false);
    let r = DatasetReader::open(&path).unwrap();
    let ok = (0..200usize).into_par_iter().all(|k| {
        let (i, t) = (k % 3, k % 4);
        r.frame(i, t).unwrap() == demos[i].agentview[t]
    });
    assert!(ok);
}
