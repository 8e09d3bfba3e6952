//! The batch loader: a background thread draws samples from a [`SampleStream`], decodes their
//! frames and resizes them to the model's input size on a dedicated rayon pool, and hands
//! finished batches over a bounded channel, so decoding runs ahead of the training step while
//! memory stays bounded (`prefetch` batches, never the dataset). A frame is one `pread` +
//! inflate outside libhdf5 where the file's layout allows (`format/direct.rs`), so the pool's
//! threads decode in parallel.
//!
//! What a sample holds:
//! - the agentview frame at its step t and, when asked ([`LoaderOptions::wrist`]), the
//!   eye-in-hand frame at t, both resized the same way ([`resize`]);
//! - the action chunk: the demo's next K actions t..t+K-1 ([`action_window`]). Past the demo's
//!   end the last action is repeated. We repeat rather than mask because the last action of a
//!   demo is the hold that ends it: repeating keeps the chunk's gripper state (closed stays
//!   closed, open stays open) and teaches the policy to stay put at the end, and every target
//!   stays a real action the tokenizer's statistics cover. K = 1 is exactly the single action
//!   at t;
//! - proprioception at t, the instruction and the task.
//!
//! Training augmentation ([`crate::augment`]) is applied to the model-size frames when
//! configured: a random shift and an optional colour jitter, drawn independently per camera
//! from (seed, the sample's epoch and position in the stream, camera), so batches do not depend
//! on threads or timing.
//!
//! Held-out validation frames ([`decode_validation`]) go through the same decoding, never
//! augmented.
//!
//! Each batch carries the stream state *after* it was drawn: a checkpoint taken after training on
//! batch k stores that state, and a resumed run continues with batch k+1 exactly (with the same
//! augmentation draws, which depend on stream positions only).
use crate::augment::{Augment, Camera};
use crate::error::{DataError, Result};
use crate::format::Image;
use crate::stats::ACTION_DIM;
use crate::stream::{Sample, SampleStream, StreamState};
use crate::training_set::{DemoData, TrainingSet, PROPRIO_DIM};
use rayon::prelude::*;
use std::sync::mpsc::{sync_channel, Receiver};
use std::sync::Arc;
use std::thread::JoinHandle;

/// One batch in plain memory (the trainer turns it into tensors).
#[derive(Debug, Clone)]
pub struct RawBatch {
    /// Side of the square frames.
    pub image_size: usize,
    /// B agentview frames, each image_size x image_size x 3, upright, row-major.
    pub images: Vec<u8>,
    /// B eye-in-hand frames laid out like `images`; `None` when the loader was not asked for
    /// them.
    pub wrist: Option<Vec<u8>>,
    pub proprio: Vec<[f32; PROPRIO_DIM]>,
    /// Per sample, its action chunk: K actions in time order (`actions[b][0]` is the action at
    /// the observed frame).
    pub actions: Vec<Vec<[f32; ACTION_DIM]>>,
    /// Instruction index (into `TrainingSet::instructions`) per sample.
    pub instructions: Vec<usize>,
    pub tasks: Vec<usize>,
    pub state_after: StreamState,
}

impl RawBatch {
    pub fn len(&self) -> usize {
        self.actions.len()
    }
    pub fn is_empty(&self) -> bool {
        self.actions.is_empty()
    }
    /// Actions per sample (K).
    pub fn chunk(&self) -> usize {
        self.actions.first().map_or(0, Vec::len)
    }
}

/// What the loader produces.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoaderOptions {
    pub batch_size: usize,
    /// Side of the model-size frames.
    pub image_size: usize,
    /// Actions per sample (K >= 1).
    pub chunk: usize,
    /// Also decode the eye-in-hand frames.
    pub wrist: bool,
    /// Training augmentation (default: none).
    pub augment: Augment,
    /// Finished batches kept ahead.
    pub prefetch: usize,
    /// Decoding threads.
    pub threads: usize,
}

/// The chunk of `k` actions starting at step `t`: `actions[t..t + k]`, with the last action
/// repeated for steps past the end (see the module docs). Empty when `actions` is. Pure function.
pub fn action_window<A: Copy>(actions: &[A], t: usize, k: usize) -> Vec<A> {
    match actions.len() {
        0 => Vec::new(),
        n => (t..t + k).map(|i| actions[i.min(n - 1)]).collect(),
    }
}

/// Resizes an upright frame to `size` x `size`: box averaging when the source is an integer
/// multiple (e.g. 128 → 64), nearest neighbour otherwise. Pure function.
pub fn resize(img: &Image, size: usize) -> Vec<u8> {
    if img.h == size && img.w == size {
        return img.data.clone();
    }
    let mut out = vec![0u8; size * size * 3];
    if img.h.is_multiple_of(size) && img.w.is_multiple_of(size) {
        // Row slices and a per-row accumulator: no index arithmetic in the inner loops (this
        // runs once per sampled frame, next to the inflate).
        let (fy, fx) = (img.h / size, img.w / size);
        let n = (fy * fx) as u32;
        let mut acc = vec![0u32; size * 3];
        for (y, out_row) in out.chunks_exact_mut(size * 3).enumerate() {
            acc.fill(0);
            for row in img.data[y * fy * img.w * 3..(y + 1) * fy * img.w * 3].chunks_exact(img.w * 3) {
                for (a, block) in acc.chunks_exact_mut(3).zip(row.chunks_exact(fx * 3)) {
                    for px in block.chunks_exact(3) {
                        a[0] += u32::from(px[0]);
                        a[1] += u32::from(px[1]);
                        a[2] += u32::from(px[2]);
                    }
                }
            }
            for (o, &s) in out_row.iter_mut().zip(&acc) {
                *o = ((s + n / 2) / n) as u8;
            }
        }
    } else {
        for y in 0..size {
            let sy = y * img.h / size;
            for x in 0..size {
                let sx = x * img.w / size;
                let (d, s) = ((y * size + x) * 3, (sy * img.w + sx) * 3);
                out[d..d + 3].copy_from_slice(&img.data[s..s + 3]);
            }
        }
    }
    out
}

/// One frame to decode: frame `frame` of `demo`, with the stream position its augmentation
/// draw depends on.
struct Item<'a> {
    demo: &'a DemoData,
    frame: usize,
    epoch: u64,
    position: usize,
}

/// Decodes the frame of one item and camera at model size, augmented.
fn decode_frame(set: &TrainingSet, it: &Item<'_>, o: &LoaderOptions, camera: Camera) -> Result<Vec<u8>> {
    let d = it.demo;
    let (path, source) = &set.files[d.file];
    let img: Image = match camera {
        Camera::Agentview => source.frame(path, d.demo, it.frame)?,
        Camera::Wrist => source
            .wrist_frame(path, d.demo, it.frame)?
            .ok_or_else(|| DataError::MissingWrist { path: path.clone(), dataset: source.wrist_location(d.demo) })?,
    };
    let mut out = resize(&img, o.image_size);
    if !o.augment.is_off() {
        o.augment.apply(&mut out, o.image_size, &o.augment.draw(it.epoch, it.position, camera));
    }
    Ok(out)
}

/// Decodes one batch of samples (frames on the current rayon pool).
pub fn decode_batch(
    set: &TrainingSet,
    samples: &[Sample],
    o: &LoaderOptions,
    state_after: StreamState,
) -> Result<RawBatch> {
    let items = samples
        .iter()
        .map(|s| {
            let demo = set
                .demos
                .get(s.entry)
                .ok_or_else(|| DataError::Stream { reason: format!("sample entry {} out of range", s.entry) })?;
            Ok(Item { demo, frame: s.frame, epoch: s.epoch, position: s.position })
        })
        .collect::<Result<Vec<_>>>()?;
    decode_items(set, &items, o, state_after)
}

/// Decodes held-out validation frames, (index into [`TrainingSet::val`], frame) each, as one
/// batch without augmentation whatever `o` says (frames on the current rayon pool). The batch's
/// `state_after` is meaningless (all zeros): validation draws nothing from the stream.
pub fn decode_validation(set: &TrainingSet, frames: &[(usize, usize)], o: &LoaderOptions) -> Result<RawBatch> {
    let items = frames
        .iter()
        .map(|&(v, frame)| {
            let demo = set
                .val
                .get(v)
                .ok_or_else(|| DataError::Stream { reason: format!("validation demo {v} out of range") })?;
            if frame >= demo.actions.len() {
                return Err(DataError::Stream { reason: format!("validation demo {v} has no frame {frame}") });
            }
            Ok(Item { demo, frame, epoch: 0, position: 0 })
        })
        .collect::<Result<Vec<_>>>()?;
    let plain = LoaderOptions { augment: Augment::default(), ..*o };
    decode_items(set, &items, &plain, StreamState { epoch: 0, position: 0, fingerprint: 0 })
}

fn decode_items(
    set: &TrainingSet,
    items: &[Item<'_>],
    o: &LoaderOptions,
    state_after: StreamState,
) -> Result<RawBatch> {
    let cameras: &[Camera] = if o.wrist { &[Camera::Agentview, Camera::Wrist] } else { &[Camera::Agentview] };
    let jobs: Vec<(&Item<'_>, Camera)> = items.iter().flat_map(|s| cameras.iter().map(move |&c| (s, c))).collect();
    let frames: Vec<Result<Vec<u8>>> = jobs.par_iter().map(|(s, c)| decode_frame(set, s, o, *c)).collect();
    let frame_bytes = o.image_size * o.image_size * 3;
    let mut images = Vec::with_capacity(items.len() * frame_bytes);
    let mut wrist = o.wrist.then(|| Vec::with_capacity(items.len() * frame_bytes));
    for ((_, c), f) in jobs.iter().zip(frames) {
        match (c, &mut wrist) {
            (Camera::Wrist, Some(w)) => w.extend_from_slice(&f?),
            _ => images.extend_from_slice(&f?),
        }
    }
    let mut b = RawBatch {
        image_size: o.image_size,
        images,
        wrist,
        proprio: Vec::with_capacity(items.len()),
        actions: Vec::with_capacity(items.len()),
        instructions: Vec::with_capacity(items.len()),
        tasks: Vec::with_capacity(items.len()),
        state_after,
    };
    for it in items {
        let d = it.demo;
        b.actions.push(action_window(&d.actions, it.frame, o.chunk.max(1)));
        b.proprio.push(d.proprio[it.frame]);
        b.instructions.push(d.instruction);
        b.tasks.push(d.task);
    }
    Ok(b)
}

/// Background batch producer.
pub struct Loader {
    rx: Receiver<Result<RawBatch>>,
    handle: Option<JoinHandle<()>>,
}

impl Loader {
    /// Starts decoding batches from `stream` as `opts` says, keeping at most `opts.prefetch`
    /// finished batches in memory.
    pub fn start(set: Arc<TrainingSet>, mut stream: SampleStream, opts: LoaderOptions) -> Result<Self> {
        if opts.wrist {
            set.require_wrist()?;
        }
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(opts.threads.max(1))
            .thread_name(|i| format!("loader-{i}"))
            .build()
            .map_err(|e| DataError::Stream { reason: format!("loader thread pool: {e}") })?;
        let (tx, rx) = sync_channel(opts.prefetch.max(1));
        let handle = std::thread::Builder::new()
            .name("loader".into())
            .spawn(move || loop {
                let samples = stream.next_batch(opts.batch_size);
                let state = stream.state();
                let b = pool.install(|| decode_batch(&set, &samples, &opts, state));
                let failed = b.is_err();
                if tx.send(b).is_err() || failed {
                    return;
                }
            })
            .map_err(|e| DataError::Stream { reason: format!("starting the loader thread: {e}") })?;
        Ok(Self { rx, handle: Some(handle) })
    }

    /// The next batch (blocks until it is decoded).
    pub fn next_batch(&self) -> Result<RawBatch> {
        self.rx.recv().map_err(|_| DataError::Stream { reason: "the loader thread stopped".into() })?
    }
}

impl Drop for Loader {
    fn drop(&mut self) {
        // Dropping the receiver makes the producer's next send fail and the thread return.
        let (_tx, rx) = sync_channel(1);
        drop(std::mem::replace(&mut self.rx, rx));
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn action_window_repeats_the_last_action_past_the_end() {
        let a = [10, 11, 12, 13];
        assert_eq!(action_window(&a, 0, 3), vec![10, 11, 12]);
        assert_eq!(action_window(&a, 2, 3), vec![12, 13, 13]);
        assert_eq!(action_window(&a, 3, 4), vec![13, 13, 13, 13]);
        // K = 1 is the single action at t, as before chunks.
        for t in 0..a.len() {
            assert_eq!(action_window(&a, t, 1), vec![a[t]]);
        }
        assert!(action_window::<u8>(&[], 0, 2).is_empty());
    }

    #[test]
    fn box_resize_averages_blocks() {
        let mut data = vec![0u8; 4 * 4 * 3];
        for y in 0..4 {
            for x in 0..4 {
                let v = (y * 4 + x) as u8 * 10;
                data[(y * 4 + x) * 3..(y * 4 + x) * 3 + 3].copy_from_slice(&[v, v, 255 - v]);
            }
        }
        let img = Image::new(4, 4, data).unwrap();
        let out = resize(&img, 2);
        // top-left block: values 0, 10, 40, 50 -> mean 25
        assert_eq!(&out[0..3], &[25, 25, 230]);
        assert_eq!(resize(&img, 4), img.data);
        assert_eq!(resize(&img, 3).len(), 27);
    }

    #[test]
    fn box_resize_matches_the_per_pixel_mean_for_other_factors() {
        let (h, w) = (12, 12);
        let data: Vec<u8> = (0..h * w * 3).map(|i| ((i * 37 + i / 7) % 256) as u8).collect();
        let img = Image::new(h, w, data.clone()).unwrap();
        for size in [6, 4, 3] {
            let f = h / size;
            let out = resize(&img, size);
            for y in 0..size {
                for x in 0..size {
                    for c in 0..3 {
                        let mut s = 0u32;
                        for dy in 0..f {
                            for dx in 0..f {
                                s += u32::from(data[((y * f + dy) * w + x * f + dx) * 3 + c]);
                            }
                        }
                        let n = (f * f) as u32;
                        assert_eq!(out[(y * size + x) * 3 + c], ((s + n / 2) / n) as u8, "size {size} at {y},{x},{c}");
                    }
                }
            }
        }
    }
}
