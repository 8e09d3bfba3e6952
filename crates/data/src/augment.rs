//! Training-time image augmentation, applied by the loader to model-size frames (after the
//! resize, so the shift is in model pixels): the random shift of DrQ / robomimic / LIBERO's
//! baselines (pad by `pad` px with edge replication, crop back at a random offset in
//! `[0, 2 * pad]`) and an optional brightness / contrast jitter in u8 space.
//!
//! Why a separate module: the transforms are pure functions over HWC u8 frames (unit-tested
//! here), and the random draws are a pure function of (seed, sample position in the stream,
//! camera), never of threads or timing. So same-seed runs see the same augmented pixels and a
//! resumed run continues with exactly the draws of the uninterrupted one. Each camera
//! (agentview, wrist) gets its own independent draw: the two views see different shifts, as the
//! per-camera random-shift randomisers of robomimic do.
use crate::hash::Fnv1a;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The camera a frame comes from, part of the draw's seed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Camera {
    Agentview = 0,
    Wrist = 1,
}

/// What to apply; the default is no augmentation.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Augment {
    /// Random-shift padding in model pixels (0 = off).
    pub shift_px: usize,
    /// Brightness and contrast factors are drawn from `[1 - j, 1 + j]` (0 = off).
    pub color_jitter: f32,
    /// Base seed of every draw (see [`augment_seed`]).
    pub seed: u64,
}

/// One draw for one frame: crop offsets in `[0, 2 * pad]` and the two jitter factors.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Draw {
    pub dx: usize,
    pub dy: usize,
    pub brightness: f32,
    pub contrast: f32,
}

/// The base augmentation seed of a run: derived from the training seed under its own name, so
/// it is not the stream's or the initialisation's seed.
pub fn augment_seed(train_seed: u64) -> u64 {
    Fnv1a::default().str("augment").u64(train_seed).finish()
}

impl Augment {
    pub fn is_off(&self) -> bool {
        self.shift_px == 0 && self.color_jitter == 0.0
    }

    /// The draw for the sample at `position` of `epoch` in the stream, for `camera`.
    pub fn draw(&self, epoch: u64, position: usize, camera: Camera) -> Draw {
        let s = Fnv1a::default().u64(self.seed).u64(epoch).u64(position as u64).u64(camera as u64).finish();
        let mut rng = ChaCha8Rng::seed_from_u64(s);
        let span = 2 * self.shift_px;
        let (dx, dy) = (rng.random_range(0..=span), rng.random_range(0..=span));
        let j = self.color_jitter;
        let (brightness, contrast) = if j > 0.0 {
            (rng.random_range(1.0 - j..=1.0 + j), rng.random_range(1.0 - j..=1.0 + j))
        } else {
            (1.0, 1.0)
        };
        Draw { dx, dy, brightness, contrast }
    }

    /// Augments one `size` x `size` HWC frame in place with `draw`.
    pub fn apply(&self, img: &mut Vec<u8>, size: usize, draw: &Draw) {
        if self.shift_px > 0 {
            *img = shift_crop(img, size, self.shift_px, draw.dx, draw.dy);
        }
        if self.color_jitter > 0.0 {
            jitter(img, draw.brightness, draw.contrast);
        }
    }
}

/// Random shift: the `size` x `size` HWC frame padded by `pad` px on every side with its edge
/// pixels, then cropped back to `size` x `size` at offset (`dx`, `dy`), each in `[0, 2 * pad]`
/// (larger values are clamped). Output pixel (y, x) is input pixel
/// (clamp(y + dy - pad), clamp(x + dx - pad)); `dx = dy = pad` is the identity.
pub fn shift_crop(img: &[u8], size: usize, pad: usize, dx: usize, dy: usize) -> Vec<u8> {
    let (dx, dy) = (dx.min(2 * pad) as isize, dy.min(2 * pad) as isize);
    let last = size as isize - 1;
    let src = |v: usize, d: isize| (v as isize + d - pad as isize).clamp(0, last) as usize;
    let mut out = vec![0u8; size * size * 3];
    for (y, row) in out.chunks_exact_mut(size * 3).enumerate() {
        let sy = src(y, dy);
        let in_row = &img[sy * size * 3..(sy + 1) * size * 3];
        for (x, px) in row.chunks_exact_mut(3).enumerate() {
            let sx = src(x, dx);
            px.copy_from_slice(&in_row[sx * 3..sx * 3 + 3]);
        }
    }
    out
}

fn to_u8(v: f32) -> u8 {
    v.round().clamp(0.0, 255.0) as u8
}

/// Colour jitter of an HWC frame in place, in the order and with the meaning of torchvision's
/// `ColorJitter`: brightness multiplies every value by `brightness`; contrast blends with the
/// frame's mean grey level, `(v - m) * contrast + m`. Each step rounds and clamps to u8. A factor
/// of exactly 1 leaves the frame untouched.
pub fn jitter(img: &mut [u8], brightness: f32, contrast: f32) {
    if brightness != 1.0 {
        for v in img.iter_mut() {
            *v = to_u8(f32::from(*v) * brightness);
        }
    }
    if contrast != 1.0 && !img.is_empty() {
        let grey: f64 = img
            .chunks_exact(3)
            .map(|p| 0.299 * f64::from(p[0]) + 0.587 * f64::from(p[1]) + 0.114 * f64::from(p[2]))
            .sum();
        let m = (grey / (img.len() / 3) as f64) as f32;
        for v in img.iter_mut() {
            *v = to_u8((f32::from(*v) - m) * contrast + m);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(size: usize) -> Vec<u8> {
        (0..size * size * 3).map(|i| ((i * 7 + i / 3) % 251) as u8).collect()
    }

    fn px(img: &[u8], size: usize, y: usize, x: usize) -> &[u8] {
        &img[(y * size + x) * 3..(y * size + x) * 3 + 3]
    }

    #[test]
    fn zero_shift_is_the_identity() {
        let img = frame(8);
        assert_eq!(shift_crop(&img, 8, 0, 0, 0), img);
        assert_eq!(shift_crop(&img, 8, 3, 3, 3), img, "the centred crop of the padded frame");
    }

    #[test]
    fn a_known_shift_moves_a_known_pixel() {
        let size = 8;
        let img = frame(size);
        // pad 2, dx = 4, dy = 1: output (y, x) = input (y - 1, x + 2).
        let out = shift_crop(&img, size, 2, 4, 1);
        assert_eq!(px(&out, size, 3, 2), px(&img, size, 2, 4));
        assert_eq!(px(&out, size, 7, 5), px(&img, size, 6, 7));
    }

    #[test]
    fn borders_replicate_the_edge_pixels() {
        let size = 6;
        let img = frame(size);
        // dx = dy = 0 with pad 2: the frame moves 2 px right and down; rows and columns 0..2
        // repeat the top / left edge.
        let out = shift_crop(&img, size, 2, 0, 0);
        for y in 0..size {
            for x in 0..size {
                let (sy, sx) = (y.saturating_sub(2), x.saturating_sub(2));
                assert_eq!(px(&out, size, y, x), px(&img, size, sy, sx), "at {y},{x}");
            }
        }
        // dx = dy = 2 * pad: moved up-left; the last 2 rows and columns repeat the bottom / right edge.
        let out = shift_crop(&img, size, 2, 4, 4);
        assert_eq!(px(&out, size, 5, 5), px(&img, size, 5, 5));
        assert_eq!(px(&out, size, 4, 0), px(&img, size, 5, 2));
    }

    #[test]
    fn zero_jitter_is_the_identity_and_factors_act_as_documented() {
        let img = frame(4);
        let mut same = img.clone();
        jitter(&mut same, 1.0, 1.0);
        assert_eq!(same, img);
        let mut b = vec![100u8, 200, 10];
        jitter(&mut b, 1.2, 1.0);
        assert_eq!(b, vec![120, 240, 12]);
        let mut sat = vec![250u8, 250, 250];
        jitter(&mut sat, 1.2, 1.0);
        assert_eq!(sat, vec![255, 255, 255], "clamped");
        // Two grey pixels 100 and 200 (mean 150): contrast 0.5 pulls them to 125 and 175.
        let mut c = vec![100u8, 100, 100, 200, 200, 200];
        jitter(&mut c, 1.0, 0.5);
        assert_eq!(c, vec![125, 125, 125, 175, 175, 175]);
    }

    #[test]
    fn draws_depend_on_seed_position_and_camera_only() {
        let a = Augment { shift_px: 4, color_jitter: 0.2, seed: augment_seed(3) };
        let d = a.draw(1, 17, Camera::Agentview);
        assert_eq!(d, a.draw(1, 17, Camera::Agentview));
        assert!(d.dx <= 8 && d.dy <= 8);
        assert!((0.8..=1.2).contains(&d.brightness) && (0.8..=1.2).contains(&d.contrast));
        let others = [a.draw(1, 18, Camera::Agentview), a.draw(2, 17, Camera::Agentview), a.draw(1, 17, Camera::Wrist)];
        assert!(others.iter().all(|o| *o != d), "{d:?} vs {others:?}");
        let b = Augment { seed: augment_seed(4), ..a };
        assert_ne!(b.draw(1, 17, Camera::Agentview), d);
        // Off: the identity draw, and `apply` leaves the frame alone.
        let off = Augment::default();
        assert!(off.is_off());
        let draw = off.draw(0, 0, Camera::Wrist);
        assert_eq!(draw, Draw { dx: 0, dy: 0, brightness: 1.0, contrast: 1.0 });
        let mut img = frame(8);
        off.apply(&mut img, 8, &draw);
        assert_eq!(img, frame(8));
    }
}
