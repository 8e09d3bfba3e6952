//! Interop with h5py (the venv's Python): a file h5py writes in LIBERO's official layout
//! (opengl, upside-down frames) reads correctly and upright here; a file we write passes an
//! h5py check of attributes, shapes, dtypes, chunking and values. Needs the project venv
//! (scripts/setup.sh), so the tests are ignored by a plain `cargo test`.

mod format_support;

use data::format::{validate, DatasetReader, DatasetWriter, ImageConvention};
use format_support::*;

fn check_official_like(path: &std::path::Path, lenient: bool) {
    let r = DatasetReader::open(path).unwrap();
    let h = r.header();
    assert_eq!(h.image_convention, ImageConvention::OpenGl);
    assert_eq!(h.language_instruction(), Some(INSTRUCTION));
    assert_eq!(h.env_name, "Libero_Tabletop_Manipulation");
    assert_eq!(h.bddl_file_content, "(define (problem LIBERO_Tabletop_Manipulation))");
    assert_eq!(h.env_args["env_kwargs"]["camera_heights"], 8);
    assert_eq!(r.num_demos(), 11);
    let names = r.demo_names();
    assert_eq!(names[2], "demo_2");
    assert_eq!(names[10], "demo_10");
    for i in 0..11 {
        let t_len = 3 + i;
        assert_eq!(r.demo_len(i).unwrap(), t_len);
        // h5py's default storage, as in create_dataset.py, is read without libhdf5; the lenient
        // file (multi-frame gzip chunks behind a user block) through libhdf5
        assert_eq!(r.frame_access(i).unwrap(), if lenient { "hdf5" } else { "contiguous" });
        for t in [0, t_len - 1] {
            let up = image(8, 6, |y, x, c| pixel(i, t, y, x, c));
            assert_eq!(r.frame(i, t).unwrap(), up, "demo {i} frame {t} not upright");
            let wrist = r.wrist_frame(i, t).unwrap();
            if lenient {
                assert_eq!(wrist, None);
            } else {
                assert_eq!(wrist, Some(image(8, 6, |y, x, c| wrist_pixel(i, t, y, x, c))));
            }
        }
        let acts = r.actions(i).unwrap();
        assert_eq!(acts.len(), t_len);
        assert_eq!(acts[2][6], action(i, 2, 6) as f32);
        let demo = r.read_demo(i).unwrap();
        assert_eq!(demo.rewards[t_len - 1], 1);
        assert_eq!(demo.dones[..t_len - 1].iter().map(|&v| v as usize).sum::<usize>(), 0);
        assert_eq!(demo.dones[t_len - 1], 1);
        assert_eq!(demo.model_file, format!("<mujoco model=\"demo{i}\"/>"));
        assert_eq!(demo.states[1].len(), STATE_DIM);
        let tol = if lenient { 1e-3 } else { 0.0 };
        assert!((demo.states[1][4] - state(i, 1, 4)).abs() <= tol * state(i, 1, 4).abs());
        assert_eq!(demo.init_state, (0..STATE_DIM).map(|j| state(i, 0, j)).collect::<Vec<_>>());
        assert!(demo.extra.is_empty(), "{:?}", demo.extra);
        assert_eq!(demo.agentview[1], image(8, 6, |y, x, c| pixel(i, 1, y, x, c)));
    }
    let rep = validate(path).unwrap();
    assert_eq!(rep.num_demos, 11);
    assert_eq!(rep.total_frames, (0..11).map(|i| 3 + i).sum::<usize>());
    assert_eq!(rep.image_size, (8, 6));
}

#[test]
#[ignore = "needs scripts/setup.sh (LIBERO venv)"]
fn reads_h5py_official_layout_upright() {
    let _guard = spawn_guard();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("official.hdf5");
    run_python("write_official.py", &[path.to_str().unwrap(), "official"]);
    check_official_like(&path, false);
}

#[test]
#[ignore = "needs scripts/setup.sh (LIBERO venv)"]
fn reads_f32_int64_bool_and_fixed_string_variants() {
    let _guard = spawn_guard();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("lenient.hdf5");
    run_python("write_official.py", &[path.to_str().unwrap(), "lenient"]);
    check_official_like(&path, true);
}

#[test]
#[ignore = "needs scripts/setup.sh (LIBERO venv)"]
fn h5py_reads_our_files() {
    let _guard = spawn_guard();
    for (conv, wrist) in [(ImageConvention::OpenCv, true), (ImageConvention::OpenGl, false)] {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("ours.hdf5");
        let mut w = DatasetWriter::create(&path, &header(conv)).unwrap();
        for d in 0..3 {
            w.add_demo(&make_demo(d, 4 + d, 8, 6, wrist)).unwrap();
        }
        w.finish().unwrap();
        let out = run_python(
            "check_ours.py",
            &[path.to_str().unwrap(), "3", "4", "8", "6", if wrist { "1" } else { "0" }, conv.as_str()],
        );
        assert_eq!(out.trim(), "ok");
    }
}

/// libhdf5 holds an flock on open files; a child spawned while one is open must not inherit
/// the descriptor (else it keeps the lock after we close and h5py cannot open the file).
#[test]
#[ignore = "needs scripts/setup.sh (LIBERO venv)"]
fn spawned_children_do_not_inherit_hdf5_locks() {
    let _guard = spawn_guard();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("locked.hdf5");
    let mut w = DatasetWriter::create(&path, &header(ImageConvention::OpenCv)).unwrap();
    for d in 0..2 {
        w.add_demo(&make_demo(d, 4 + d, 8, 6, false)).unwrap();
    }
    let reader_of_other = {
        let other = dir.path().join("other.hdf5");
        let mut w2 = DatasetWriter::create(&other, &header(ImageConvention::OpenCv)).unwrap();
        w2.add_demo(&make_demo(0, 4, 8, 6, false)).unwrap();
        w2.finish().unwrap();
        DatasetReader::open(&other).unwrap()
    };
    // a long-lived child started while both files are open
    // (it blocks on its stdin until killed, however long the check below takes)
    let mut child = std::process::Command::new(venv_python())
        .args(["-c", "import sys; sys.stdin.read()"])
        .stdin(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    w.finish().unwrap();
    let out = run_python("check_ours.py", &[path.to_str().unwrap(), "2", "4", "8", "6", "0", "opencv"]);
    child.kill().unwrap();
    child.wait().unwrap();
    assert_eq!(out.trim(), "ok");
    assert_eq!(reader_of_other.num_demos(), 1);
}
