//! A killed training run resumes with exactly the same sample order: the stream state is
//! saved to JSON mid-epoch (and at an epoch boundary), a new stream is built from the same
//! entries and state, and its samples must equal those of an uninterrupted stream.

use data::stream::{DemoEntry, SampleStream, Sampling, StreamState};

fn entries() -> Vec<DemoEntry> {
    let counts = [46, 28, 19, 15, 11, 9, 8, 7, 6, 5];
    let mut out = Vec::new();
    for (task, &n) in counts.iter().enumerate() {
        for demo in 0..n {
            let len = 30 + (demo * 17 + task * 5) % 40;
            out.push(DemoEntry { task, instruction: task, len, file: task, demo, augmented: false });
        }
    }
    out
}

fn augmented() -> Vec<DemoEntry> {
    // Six approach-only demos for each tail task (paper's best setting), own instruction ids.
    (3..10)
        .flat_map(|task| {
            (0..6).map(move |demo| DemoEntry {
                task,
                instruction: 10 + task,
                len: 12 + demo,
                file: 20 + task,
                demo,
                augmented: true,
            })
        })
        .collect()
}

fn build(sampling: Sampling, seed: u64, state: Option<StreamState>) -> SampleStream {
    match (sampling, state) {
        (Sampling::Natural, None) => SampleStream::apa(entries(), augmented(), seed).unwrap(),
        (s, None) => SampleStream::new(entries(), s, seed).unwrap(),
        (Sampling::Natural, Some(st)) => {
            let mut all = entries();
            all.extend(augmented());
            SampleStream::resume(all, Sampling::Natural, seed, st).unwrap()
        }
        (s, Some(st)) => SampleStream::resume(entries(), s, seed, st).unwrap(),
    }
}

fn pairs(stream: &mut SampleStream, n: usize) -> Vec<(usize, usize, u64, usize)> {
    stream.next_batch(n).into_iter().map(|s| (s.entry, s.frame, s.epoch, s.position)).collect()
}

#[test]
fn resume_after_kill_gives_the_same_order() {
    let dir = tempfile::tempdir().unwrap();
    for sampling in [Sampling::Natural, Sampling::Resampled { q: 0.25 }, Sampling::Resampled { q: 1.0 }] {
        let mut reference = build(sampling, 42, None);
        let epoch_len = reference.epoch_len();
        let expected = pairs(&mut reference, 2 * epoch_len + 500);

        // Kill points: mid-epoch, exactly at the end of epoch 0, and early in epoch 2.
        for kill_at in [1234, epoch_len, 2 * epoch_len + 17] {
            let mut run = build(sampling, 42, None);
            let before = pairs(&mut run, kill_at);
            let path = dir.path().join("stream_state.json");
            run.state().save(&path).unwrap();
            drop(run);

            let state = StreamState::load(&path).unwrap();
            let mut resumed = build(sampling, 42, Some(state));
            let after = pairs(&mut resumed, expected.len() - kill_at);
            let mut joined = before;
            joined.extend(after);
            assert_eq!(joined, expected, "{sampling:?}, killed after {kill_at} samples");
        }
    }
}

#[test]
fn same_seed_same_order_other_seed_other_order() {
    for sampling in [Sampling::Natural, Sampling::Resampled { q: 0.5 }] {
        let a = pairs(&mut build(sampling, 7, None), 5000);
        let b = pairs(&mut build(sampling, 7, None), 5000);
        let c = pairs(&mut build(sampling, 8, None), 5000);
        assert_eq!(a, b, "{sampling:?}");
        assert_ne!(a, c, "{sampling:?}");
    }
}

#[test]
fn apa_stream_visits_originals_and_augmented_demos_once_per_epoch() {
    let mut stream = SampleStream::apa(entries(), augmented(), 3).unwrap();
    let n_frames: usize = entries().iter().chain(augmented().iter()).map(|e| e.len).sum();
    assert_eq!(stream.epoch_len(), n_frames);
    let mut seen = std::collections::HashSet::new();
    let mut augmented_frames = 0;
    for s in stream.next_batch(n_frames) {
        assert!(seen.insert((s.entry, s.frame)), "frame visited twice in one epoch");
        augmented_frames += usize::from(stream.entries()[s.entry].augmented);
    }
    assert_eq!(augmented_frames, augmented().iter().map(|e| e.len).sum::<usize>());
    assert_eq!(stream.remaining_in_epoch(), 0);
    assert_eq!(stream.next_sample().epoch, 1);
    // Flags must match the list they come in.
    assert!(SampleStream::apa(augmented(), vec![], 0).is_err());
    assert!(SampleStream::apa(entries(), entries(), 0).is_err());
}

#[test]
fn state_from_a_different_stream_is_refused() {
    let mut run = SampleStream::new(entries(), Sampling::Resampled { q: 0.5 }, 1).unwrap();
    run.next_batch(10);
    let state = run.state();
    let msg = SampleStream::resume(entries(), Sampling::Resampled { q: 0.75 }, 1, state).unwrap_err().to_string();
    assert!(msg.contains("fingerprint"), "{msg}");
    assert!(SampleStream::resume(entries(), Sampling::Resampled { q: 0.5 }, 2, state).is_err());
    let mut fewer = entries();
    fewer.pop();
    assert!(SampleStream::resume(fewer, Sampling::Resampled { q: 0.5 }, 1, state).is_err());
    let beyond = StreamState { position: run.epoch_len() + 1, ..state };
    assert!(SampleStream::resume(entries(), Sampling::Resampled { q: 0.5 }, 1, beyond).is_err());
}
