//! LeRobot v3.0 datasets without Python: our writer's output reads back exactly (frames upright,
//! actions, states, tasks), a training set builds from it by instruction, and corrupt inputs
//! (unknown or v2.x codebase version, truncated parquet, a video the metadata points at but that
//! is missing, a task the dataset does not hold) fail with a message naming the file.

mod lerobot_support;

use std::sync::Arc;

use arrow_array::{ArrayRef, Float32Array, Int64Array, RecordBatch};
use data::lerobot::{Camera, Dataset, Mapping};
use data::task_set::{parse_counts, parse_task_set};
use data::training_set::{SetSpec, TrainingSet};
use lerobot_support::*;

#[test]
fn our_dataset_reads_back_exactly() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ds");
    write(&root, 5);
    let d = Dataset::open(&root, &Mapping::default()).unwrap();
    assert_eq!(d.episodes().len(), 5);
    assert_eq!(d.tasks(), TASKS.to_vec());
    assert_eq!(d.frame_size(Camera::Agentview).unwrap(), (H, W));
    assert!(d.has_wrist());
    for (i, e) in d.episodes().iter().enumerate() {
        assert_eq!(e.index, i);
        assert_eq!(e.len, len(i));
        assert_eq!(e.task, TASKS[i % 2]);
        for t in 0..e.len {
            assert_eq!(d.frame(i, t, Camera::Agentview).unwrap(), frame(0, i, t), "episode {i} frame {t}");
            assert_eq!(d.frame(i, t, Camera::Wrist).unwrap(), frame(1, i, t), "episode {i} wrist {t}");
            assert_eq!(d.actions(i)[t], std::array::from_fn(|j| action(i, t, j)));
            assert_eq!(d.states(i)[t], std::array::from_fn(|j| state(i, t, j)));
        }
        assert!(d.frame(i, e.len, Camera::Agentview).is_err());
    }
    // rotate_180 turns every frame.
    let m = Mapping { rotate_180: true, ..Mapping::default() };
    let r = Dataset::open(&root, &m).unwrap();
    let mut up = frame(0, 2, 1);
    up.rotate_180();
    assert_eq!(r.frame(2, 1, Camera::Agentview).unwrap(), up);
    // the metadata files exist and info.json says v3.0
    let info: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(root.join("meta/info.json")).unwrap()).unwrap();
    assert_eq!(info["codebase_version"], "v3.0");
    assert_eq!(info["total_frames"], (0..5).map(len).sum::<usize>());
    let stats: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(root.join("meta/stats.json")).unwrap()).unwrap();
    assert_eq!(stats["action"]["mean"].as_array().unwrap().len(), 7);
    assert_eq!(stats["observation.images.image"]["mean"].as_array().unwrap().len(), 3);
}

/// The cache of decoded row groups changes no frame: without one, with one so small it evicts
/// on every other read, and with the default, frames read in a scattered order (both cameras
/// interleaved, revisits included) equal what was written.
#[test]
fn frames_are_the_same_whatever_the_cache_budget() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ds");
    write(&root, 4);
    // one row group of one camera is a few KB of PNG: 6 KB holds about one
    for budget in [Some(0), Some(6 << 10), None] {
        let mut d = Dataset::open(&root, &Mapping::default()).unwrap();
        if let Some(b) = budget {
            d.set_cache_budget(b);
        }
        for k in 0..60usize {
            let i = (k * 7) % 4;
            let t = (k * 5) % len(i);
            let (cam, c) = if k % 3 == 0 { (Camera::Wrist, 1) } else { (Camera::Agentview, 0) };
            assert_eq!(d.frame(i, t, cam).unwrap(), frame(c, i, t), "budget {budget:?}: episode {i} frame {t}");
        }
        let (entries, bytes) = d.cache_usage();
        match budget {
            Some(0) => assert_eq!((entries, bytes), (0, 0)),
            Some(b) => assert!(bytes <= b, "{bytes} > {b}"),
            None => assert_eq!(entries, 8, "4 episodes' row groups × 2 cameras"),
        }
    }
}

#[test]
fn a_training_set_builds_from_a_lerobot_root_by_instruction() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ds");
    write(&root, 6);
    let tasks = parse_task_set("core:1,4").unwrap();
    let counts = parse_counts("all", &tasks).unwrap();
    let spec = SetSpec::new(&root, &tasks, &counts);
    let set = TrainingSet::build(&spec).unwrap();
    assert_eq!(set.demos.len(), 6);
    assert_eq!(set.image_size, (H, W));
    set.require_wrist().unwrap();
    // task 0 (core 1) holds the even episodes, task 1 (core 4) the odd ones
    for d in &set.demos {
        let (_, src) = &set.files[d.file];
        let name = &src.demo_names()[d.demo];
        let ep: usize = name.trim_start_matches("episode_").parse().unwrap();
        assert_eq!(ep % 2, d.task, "{name}");
        assert_eq!(d.actions[1], std::array::from_fn(|j| action(ep, 1, j)));
        assert_eq!(d.proprio[0], std::array::from_fn(|j| state(ep, 0, j)));
        let (path, src) = &set.files[d.file];
        assert_eq!(src.frame(path, d.demo, 2).unwrap(), frame(0, ep, 2));
    }
    // a task the dataset does not hold is named, with the dataset's tasks
    let other = parse_task_set("core:2").unwrap();
    let counts = parse_counts("all", &other).unwrap();
    let e = TrainingSet::build(&SetSpec { tasks: &other, counts: &counts, ..spec }).err().unwrap().to_string();
    assert!(e.contains("next to the cookie box") && e.contains("has no episodes") && e.contains(TASKS[1]), "{e}");
    // APA's HDF5 lookup refuses a LeRobot root and says what it lacks
    let e = data::training_set::task_file(&root, tasks[0]).unwrap_err().to_string();
    assert!(e.contains("LeRobot dataset") && e.contains("simulator states"), "{e}");
}

fn set_version(root: &std::path::Path, v: &str) {
    let p = root.join("meta/info.json");
    let mut info: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
    info["codebase_version"] = v.into();
    std::fs::write(&p, info.to_string()).unwrap();
}

#[test]
fn unknown_and_v2_versions_are_refused_naming_info_json() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ds");
    write(&root, 1);
    set_version(&root, "v9.9");
    let e = Dataset::open(&root, &Mapping::default()).err().unwrap().to_string();
    assert!(e.contains("meta/info.json") && e.contains("'v9.9'"), "{e}");
    set_version(&root, "v2.1");
    let e = Dataset::open(&root, &Mapping::default()).err().unwrap().to_string();
    assert!(e.contains("meta/info.json") && e.contains("convert_dataset_v21_to_v30"), "{e}");
}

#[test]
fn a_truncated_parquet_file_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ds");
    write(&root, 2);
    let data = root.join("data/chunk-000/file-000.parquet");
    let bytes = std::fs::read(&data).unwrap();
    std::fs::write(&data, &bytes[..bytes.len() / 2]).unwrap();
    let e = Dataset::open(&root, &Mapping::default()).err().unwrap().to_string();
    assert!(e.contains("data/chunk-000/file-000.parquet") && e.contains("truncated"), "{e}");
    // a truncated episode table too
    write(&dir.path().join("ds2"), 2);
    let ep = dir.path().join("ds2/meta/episodes/chunk-000/file-000.parquet");
    let bytes = std::fs::read(&ep).unwrap();
    std::fs::write(&ep, &bytes[..bytes.len() - 10]).unwrap();
    let e = Dataset::open(&dir.path().join("ds2"), &Mapping::default()).err().unwrap().to_string();
    assert!(e.contains("meta/episodes/chunk-000/file-000.parquet"), "{e}");
}

/// Turns the agentview camera into a video feature whose MP4 does not exist: info.json says
/// `video`, the episode table gets LeRobot's `videos/<key>/...` columns.
fn point_at_missing_video(root: &std::path::Path) {
    let key = "observation.images.image";
    let p = root.join("meta/info.json");
    let mut info: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
    info["features"][key]["dtype"] = "video".into();
    info["video_path"] = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4".into();
    std::fs::write(&p, info.to_string()).unwrap();
    let ep = root.join("meta/episodes/chunk-000/file-000.parquet");
    let f = std::fs::File::open(&ep).unwrap();
    let batches: Vec<RecordBatch> = parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder::try_new(f)
        .unwrap()
        .build()
        .unwrap()
        .map(|b| b.unwrap())
        .collect();
    let b = &batches[0];
    let n = b.num_rows();
    let mut cols: Vec<(String, ArrayRef)> =
        b.schema().fields().iter().zip(b.columns()).map(|(f, c)| (f.name().clone(), c.clone())).collect();
    cols.push((format!("videos/{key}/chunk_index"), Arc::new(Int64Array::from(vec![0; n]))));
    cols.push((format!("videos/{key}/file_index"), Arc::new(Int64Array::from(vec![0; n]))));
    cols.push((format!("videos/{key}/from_timestamp"), Arc::new(Float32Array::from(vec![0.0; n]))));
    cols.push((format!("videos/{key}/to_timestamp"), Arc::new(Float32Array::from(vec![1.0; n]))));
    let nb = RecordBatch::try_from_iter(cols).unwrap();
    let out = std::fs::File::create(&ep).unwrap();
    let mut w = parquet::arrow::ArrowWriter::try_new(out, nb.schema(), None).unwrap();
    w.write(&nb).unwrap();
    w.close().unwrap();
}

#[test]
fn a_missing_video_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ds");
    write(&root, 2);
    point_at_missing_video(&root);
    let e = Dataset::open(&root, &Mapping::default()).err().unwrap().to_string();
    assert!(e.contains("videos/observation.images.image/chunk-000/file-000.mp4") && e.contains("missing"), "{e}");
}

#[test]
fn mapping_errors_name_the_feature() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ds");
    write(&root, 1);
    let m = Mapping { agentview: Some("observation.images.front".into()), ..Mapping::default() };
    let e = Dataset::open(&root, &m).err().unwrap().to_string();
    assert!(e.contains("observation.images.front") && e.contains("meta/info.json"), "{e}");
    let m = Mapping { state: Some("action".into()), ..Mapping::default() };
    let e = Dataset::open(&root, &m).err().unwrap().to_string();
    assert!(e.contains("'action' has shape [7]"), "{e}");
    // no wrist camera when asked for none
    let m = Mapping { wrist: Some(String::new()), ..Mapping::default() };
    let d = Dataset::open(&root, &m).unwrap();
    assert!(!d.has_wrist());
}
