//! A LeRobot dataset converted to LIBERO HDF5 (`vla convert --from lerobot`): one file per
//! registry task, demos equal to the episodes (actions, proprio, frames upright), trained from
//! as an HDF5 root; no simulator state is invented, and reading it (what APA's replays do) is
//! refused naming the file, the demo and the `sim_state_absent` attribute.

mod lerobot_support;

use data::format::DatasetReader;
use data::lerobot::to_hdf5::lerobot_to_hdf5;
use data::lerobot::Mapping;
use data::task_set::{parse_counts, parse_task_set};
use data::training_set::{SetSpec, TrainingSet};
use lerobot_support::*;

#[test]
fn a_lerobot_dataset_converts_to_hdf5_without_simulator_state() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("lr");
    write(&root, 4);
    let out = dir.path().join("h5");
    let mut calls = 0;
    let s = lerobot_to_hdf5(&root, &out, &Mapping::default(), &mut |_, _| calls += 1).unwrap();
    assert_eq!(calls, 4);
    assert!(s.unmatched.is_empty(), "{:?}", s.unmatched);
    assert_eq!(s.frames, (0..4).map(len).sum::<usize>());
    assert_eq!(s.files.len(), 2);
    assert!(!dir.path().join("h5.tmp").exists());

    // Trained from as an HDF5 root: task core:1 holds the even episodes, core:4 the odd ones.
    let tasks = parse_task_set("core:1,4").unwrap();
    let counts = parse_counts("all", &tasks).unwrap();
    let set = TrainingSet::build(&SetSpec::new(&out, &tasks, &counts)).unwrap();
    assert_eq!(set.demos.len(), 4);
    set.require_wrist().unwrap();
    for d in &set.demos {
        let ep = 2 * d.demo + d.task;
        assert_eq!(d.actions.len(), len(ep));
        assert_eq!(d.actions[1], std::array::from_fn(|j| action(ep, 1, j)));
        assert_eq!(d.proprio[2], std::array::from_fn(|j| state(ep, 2, j)));
        let (path, src) = &set.files[d.file];
        assert_eq!(src.frame(path, d.demo, 2).unwrap(), frame(0, ep, 2), "{}", path.display());
        assert_eq!(src.wrist_frame(path, d.demo, 1).unwrap(), Some(frame(1, ep, 1)));
    }

    // What needs the simulator state is refused by name.
    let file = &s.files[0].0;
    let r = DatasetReader::open(file).unwrap();
    assert!(r.sim_state_absent(0).unwrap().unwrap().contains("episode 0"));
    for e in [r.init_state(0).unwrap_err().to_string(), r.states(0).unwrap_err().to_string()] {
        assert!(
            e.contains(&file.display().to_string()) && e.contains("data/demo_0") && e.contains("sim_state_absent"),
            "{e}"
        );
    }
    assert!(r.model_file(0).is_err());
    assert!(r.proprio(0).unwrap().joint_states.is_empty());
    assert_eq!(r.read_demo(1).unwrap().actions.len(), len(2));

    // `vla inspect`'s validation accepts the files.
    let report = data::format::validate(file).unwrap();
    assert_eq!(report.num_demos, 2);

    // An existing output is never overwritten.
    let e = lerobot_to_hdf5(&root, &out, &Mapping::default(), &mut |_, _| {}).unwrap_err().to_string();
    assert!(e.contains("already exists"), "{e}");
}

#[test]
fn the_feature_mapping_picks_what_is_converted() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("lr");
    write(&root, 2);

    // No wrist camera: the demos carry the agentview only.
    let out = dir.path().join("no-wrist");
    let no_wrist = Mapping { wrist: Some(String::new()), ..Mapping::default() };
    lerobot_to_hdf5(&root, &out, &no_wrist, &mut |_, _| {}).unwrap();
    let tasks = parse_task_set("core:1,4").unwrap();
    let counts = parse_counts("all", &tasks).unwrap();
    let set = TrainingSet::build(&SetSpec::new(&out, &tasks, &counts)).unwrap();
    assert!(set.require_wrist().is_err(), "a wrist camera was written although the mapping has none");
    let d = &set.demos[0];
    let (path, src) = &set.files[d.file];
    assert_eq!(src.frame(path, d.demo, 1).unwrap(), frame(0, 2 * d.demo + d.task, 1));
    assert_eq!(src.wrist_frame(path, d.demo, 1).unwrap(), None);

    // The wrist feature as the agentview camera: the mapping, not the name, decides.
    let out = dir.path().join("swapped");
    let swapped = Mapping {
        agentview: Some(data::lerobot::writer::WRIST.into()),
        wrist: Some(String::new()),
        ..Mapping::default()
    };
    lerobot_to_hdf5(&root, &out, &swapped, &mut |_, _| {}).unwrap();
    let set = TrainingSet::build(&SetSpec::new(&out, &tasks, &counts)).unwrap();
    let d = &set.demos[0];
    let (path, src) = &set.files[d.file];
    assert_eq!(src.frame(path, d.demo, 1).unwrap(), frame(1, 2 * d.demo + d.task, 1));

    // A feature the dataset lacks is named.
    let bad = Mapping { state: Some("observation.nothing".into()), ..Mapping::default() };
    let e = lerobot_to_hdf5(&root, &dir.path().join("bad"), &bad, &mut |_, _| {}).unwrap_err().to_string();
    assert!(e.contains("observation.nothing"), "{e}");
}
