//! The loader on real files: wrist frames come out and equal the stored frames resized like the
//! agentview; each sample carries its demo's next K actions (the last one repeated past the
//! end); augmentation is a function of the seed and the stream positions only (two loaders
//! with the same seed give identical batches whatever their thread count, another seed
//! differs); asking for the wrist camera on a file without it fails naming file and dataset.

mod format_support;

use data::augment::{augment_seed, shift_crop, Augment, Camera};
use data::format::{DatasetWriter, ImageConvention};
use data::loader::{action_window, decode_batch, resize, Loader, LoaderOptions, RawBatch};
use data::stream::{SampleStream, Sampling};
use data::task_set::parse_counts;
use data::training_set::{SetSpec, TrainingSet};
use format_support::*;
use std::path::Path;
use std::sync::Arc;

const LEN: [usize; 2] = [5, 7];

/// Core task 1's file under `root` with two 16x16 demos (wrist camera if asked).
fn training_set(root: &Path, wrist: bool) -> TrainingSet {
    let task = &data::tasks::CORE_TASKS[0].task;
    let mut w =
        DatasetWriter::create(root.join(format!("{}_demo.hdf5", task.name)), &header(ImageConvention::OpenGl)).unwrap();
    for (d, &len) in LEN.iter().enumerate() {
        w.add_demo(&make_demo(d, len, 16, 16, wrist)).unwrap();
    }
    w.finish().unwrap();
    let tasks = [task];
    let counts = parse_counts("2", &tasks).unwrap();
    TrainingSet::build(&SetSpec::new(root, &tasks, &counts)).unwrap()
}

fn options(chunk: usize, wrist: bool, augment: Augment, threads: usize) -> LoaderOptions {
    LoaderOptions { batch_size: 4, image_size: 8, chunk, wrist, augment, prefetch: 2, threads }
}

#[test]
fn wrist_frames_and_action_chunks_match_the_stored_demos() {
    let dir = tempfile::tempdir().unwrap();
    let set = training_set(dir.path(), true);
    let mut stream = SampleStream::new(set.entries(), Sampling::Natural, 1).unwrap();
    let samples = stream.next_batch(12);
    let b = decode_batch(&set, &samples, &options(3, true, Augment::default(), 1), stream.state()).unwrap();
    assert_eq!(b.len(), 12);
    assert_eq!(b.chunk(), 3);
    let wrist = b.wrist.as_ref().expect("wrist frames");
    let n = 8 * 8 * 3;
    assert_eq!((b.images.len(), wrist.len()), (12 * n, 12 * n));
    for (i, s) in samples.iter().enumerate() {
        let d = set.demos[s.entry].demo;
        let stored = make_demo(d, LEN[d], 16, 16, true);
        assert_eq!(
            &b.images[i * n..(i + 1) * n],
            &resize(&stored.agentview[s.frame], 8)[..],
            "agentview of sample {i}"
        );
        let w = &stored.eye_in_hand.as_ref().unwrap()[s.frame];
        assert_eq!(&wrist[i * n..(i + 1) * n], &resize(w, 8)[..], "wrist of sample {i}");
        assert_ne!(&wrist[i * n..(i + 1) * n], &b.images[i * n..(i + 1) * n]);
        let want: Vec<[f32; 7]> =
            (0..3).map(|k| std::array::from_fn(|j| action(d, (s.frame + k).min(LEN[d] - 1), j) as f32)).collect();
        assert_eq!(b.actions[i], want, "chunk of demo {d} at {}", s.frame);
        assert_eq!(b.actions[i], action_window(&set.demos[s.entry].actions, s.frame, 3));
    }
    // K = 1 and no wrist: one action per sample, as before chunks.
    let b1 = decode_batch(&set, &samples, &options(1, false, Augment::default(), 1), stream.state()).unwrap();
    assert!(b1.wrist.is_none());
    assert_eq!(b1.images, b.images);
    for (i, s) in samples.iter().enumerate() {
        assert_eq!(b1.actions[i], vec![set.demos[s.entry].actions[s.frame]]);
    }
}

fn batches(set: &Arc<TrainingSet>, opts: LoaderOptions, n: usize) -> Vec<RawBatch> {
    let stream = SampleStream::new(set.entries(), Sampling::Natural, 7).unwrap();
    let loader = Loader::start(set.clone(), stream, opts).unwrap();
    (0..n).map(|_| loader.next_batch().unwrap()).collect()
}

fn pixels(b: &[RawBatch]) -> Vec<(Vec<u8>, Vec<u8>)> {
    b.iter().map(|b| (b.images.clone(), b.wrist.clone().unwrap_or_default())).collect()
}

#[test]
fn augmentation_is_deterministic_in_the_seed_and_the_stream_position() {
    let dir = tempfile::tempdir().unwrap();
    let set = Arc::new(training_set(dir.path(), true));
    let aug = Augment { shift_px: 2, color_jitter: 0.2, seed: augment_seed(5) };
    // 5 batches of 4 cross the 12-sample epoch boundary.
    let a = batches(&set, options(2, true, aug, 1), 5);
    let b = batches(&set, options(2, true, aug, 2), 5);
    assert_eq!(pixels(&a), pixels(&b), "same seed, other thread count: different pixels");
    for (x, y) in a.iter().zip(&b) {
        assert_eq!((&x.actions, x.state_after), (&y.actions, y.state_after));
    }
    let plain = batches(&set, options(2, true, Augment::default(), 1), 5);
    assert_ne!(pixels(&a), pixels(&plain), "augmentation changed nothing");
    let other = batches(&set, options(2, true, Augment { seed: augment_seed(6), ..aug }, 1), 5);
    assert_ne!(pixels(&a), pixels(&other), "another seed gave the same pixels");
    // Only the pixels change: the samples, chunks and stream states are the stream's.
    for (x, y) in a.iter().zip(&plain) {
        assert_eq!((&x.actions, &x.proprio, x.state_after), (&y.actions, &y.proprio, y.state_after));
    }
}

#[test]
fn each_camera_is_shifted_by_its_own_draw_of_its_stream_position() {
    let dir = tempfile::tempdir().unwrap();
    let set = training_set(dir.path(), true);
    let aug = Augment { shift_px: 2, color_jitter: 0.0, seed: augment_seed(5) };
    let mut stream = SampleStream::new(set.entries(), Sampling::Natural, 3).unwrap();
    stream.next_batch(10);
    let samples = stream.next_batch(6); // positions 10, 11 of epoch 0, then 0..4 of epoch 1
    let b = decode_batch(&set, &samples, &options(1, true, aug, 2), stream.state()).unwrap();
    let n = 8 * 8 * 3;
    let mut differ = false;
    for (i, s) in samples.iter().enumerate() {
        let d = set.demos[s.entry].demo;
        let stored = make_demo(d, LEN[d], 16, 16, true);
        let (da, dw) = (aug.draw(s.epoch, s.position, Camera::Agentview), aug.draw(s.epoch, s.position, Camera::Wrist));
        let want_a = shift_crop(&resize(&stored.agentview[s.frame], 8), 8, 2, da.dx, da.dy);
        let want_w = shift_crop(&resize(&stored.eye_in_hand.as_ref().unwrap()[s.frame], 8), 8, 2, dw.dx, dw.dy);
        assert_eq!(&b.images[i * n..(i + 1) * n], &want_a[..], "agentview of sample {i}");
        assert_eq!(&b.wrist.as_ref().unwrap()[i * n..(i + 1) * n], &want_w[..], "wrist of sample {i}");
        differ |= (da.dx, da.dy) != (dw.dx, dw.dy);
    }
    assert!(differ, "the two cameras drew the same shift in every sample");
}

#[test]
fn wrist_asked_on_a_file_without_it_names_the_file_and_dataset() {
    let dir = tempfile::tempdir().unwrap();
    let set = Arc::new(training_set(dir.path(), false));
    let e = set.require_wrist().unwrap_err().to_string();
    assert!(e.contains("_demo.hdf5") && e.contains("data/demo_0/obs/eye_in_hand_rgb"), "{e}");
    let stream = SampleStream::new(set.entries(), Sampling::Natural, 1).unwrap();
    let e = Loader::start(set.clone(), stream, options(1, true, Augment::default(), 1))
        .err()
        .expect("wrist on wrist-less data");
    assert!(e.to_string().contains("data/demo_0/obs/eye_in_hand_rgb"), "{e}");
}
