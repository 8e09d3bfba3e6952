//! YUV to RGB for the video decoders (`av1.rs`, `h264.rs`): BT.601 limited range, the matrix
//! LeRobot's ffmpeg encode tags by default and PyAV / torchvision decode with, in integer
//! arithmetic as in swscale's C path (within ±1 of it).
//!
//! Why rows of planes: a frame read is one or two decoded frames and one conversion, so the
//! conversion is a large share of a random video read. Each chroma sample's three products are
//! computed once for the pixels that share it, and each channel of a row is a loop over plain
//! arrays that the compiler vectorises; only the final interleave runs pixel by pixel.

use std::path::Path;

use super::error::{LeRobotError, Result};
use crate::format::Image;

/// One 8-bit planar picture: the luma plane, the two chroma planes, their strides (bytes per
/// row) and the chroma subsampling as shifts (4:2:0 is (1, 1), 4:2:2 (1, 0), 4:4:4 (0, 0)).
pub struct Planes<'a> {
    pub width: usize,
    pub height: usize,
    pub y: &'a [u8],
    pub y_stride: usize,
    pub u: &'a [u8],
    pub u_stride: usize,
    pub v: &'a [u8],
    pub v_stride: usize,
    pub shift_x: u32,
    pub shift_y: u32,
}

/// BT.601 limited-range YUV to RGB, one pixel. Pure function.
pub fn yuv_to_rgb(y: u8, u: u8, v: u8) -> [u8; 3] {
    let c = luma(y);
    let [r, g, b] = chroma(u, v);
    [clamp(c + r), clamp(c + g), clamp(c + b)]
}

/// RGB to BT.601 limited-range YUV, one pixel (the inverse of [`yuv_to_rgb`] up to rounding).
/// Pure function; used by tests and by anyone checking colours.
pub fn rgb_to_yuv(rgb: [u8; 3]) -> [u8; 3] {
    let [r, g, b] = rgb.map(i32::from);
    let y = ((66 * r + 129 * g + 25 * b + 128) >> 8) + 16;
    let u = ((-38 * r - 74 * g + 112 * b + 128) >> 8) + 128;
    let v = ((112 * r - 94 * g - 18 * b + 128) >> 8) + 128;
    [y, u, v].map(|x| x.clamp(0, 255) as u8)
}

fn luma(y: u8) -> i32 {
    (i32::from(y) - 16) * 298
}

/// The red, green and blue terms of one chroma sample.
fn chroma(u: u8, v: u8) -> [i32; 3] {
    let d = i32::from(u) - 128;
    let e = i32::from(v) - 128;
    [409 * e, -100 * d - 208 * e, 516 * d]
}

fn clamp(x: i32) -> u8 {
    ((x + 128) >> 8).clamp(0, 255) as u8
}

/// The RGB image of a planar picture, or `None` when a plane is shorter than its size and
/// strides say. Pure function.
pub fn to_rgb(p: &Planes) -> Option<Image> {
    let (w, h) = (p.width, p.height);
    let cw = (w + (1 << p.shift_x) - 1) >> p.shift_x;
    // Per row: each chroma term widened to the row's pixels, then the three channels computed
    // as plain arrays (loops the compiler vectorises) and interleaved last.
    let mut terms = [vec![0i32; w], vec![0i32; w], vec![0i32; w]];
    let mut chan = [vec![0u8; w], vec![0u8; w], vec![0u8; w]];
    let mut data = vec![0u8; w * h * 3];
    let mut chroma_row = usize::MAX;
    for (row, out) in data.chunks_exact_mut(w * 3).enumerate() {
        let c = row >> p.shift_y;
        if c != chroma_row {
            let ur = p.u.get(c * p.u_stride..c * p.u_stride + cw)?;
            let vr = p.v.get(c * p.v_stride..c * p.v_stride + cw)?;
            for (x, (&u, &v)) in ur.iter().zip(vr).enumerate() {
                let t = chroma(u, v);
                let end = ((x + 1) << p.shift_x).min(w);
                for (k, tk) in terms.iter_mut().enumerate() {
                    tk[x << p.shift_x..end].fill(t[k]);
                }
            }
            chroma_row = c;
        }
        let yr = p.y.get(row * p.y_stride..row * p.y_stride + w)?;
        for (ch, t) in chan.iter_mut().zip(&terms) {
            for ((o, &y), &t) in ch.iter_mut().zip(yr).zip(t) {
                *o = clamp(luma(y) + t);
            }
        }
        let [r, g, b] = &chan;
        for (((px, &r), &g), &b) in out.chunks_exact_mut(3).zip(r).zip(g).zip(b) {
            px.copy_from_slice(&[r, g, b]);
        }
    }
    Some(Image { h, w, data })
}

/// [`to_rgb`] of a picture a decoder of `path` handed out, a short plane an error naming it.
pub fn decoded(path: &Path, p: &Planes) -> Result<Image> {
    to_rgb(p).ok_or_else(|| LeRobotError::video(path, "a decoded picture's planes are shorter than its size"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn colour_round_trip_stays_within_two_levels() {
        for rgb in [[0u8, 0, 0], [255, 255, 255], [200, 30, 90], [12, 240, 128], [128, 128, 128]] {
            let [y, u, v] = rgb_to_yuv(rgb);
            let back = yuv_to_rgb(y, u, v);
            for c in 0..3 {
                assert!((i32::from(back[c]) - i32::from(rgb[c])).abs() <= 2, "{rgb:?} -> {back:?}");
            }
        }
        assert_eq!(yuv_to_rgb(16, 128, 128), [0, 0, 0]);
        assert_eq!(yuv_to_rgb(235, 128, 128), [255, 255, 255]);
    }

    #[test]
    fn the_frame_conversion_is_the_pixel_conversion_with_shared_chroma() {
        // 5x3 luma with stride 7, 4:2:0 chroma 3x2 with stride 4 (odd sizes round up).
        let y: Vec<u8> = (0..21).map(|i| (i * 11 + 16) as u8).collect();
        let u: Vec<u8> = (0..8).map(|i| (i * 29 + 40) as u8).collect();
        let v: Vec<u8> = (0..8).map(|i| (200 - i * 17) as u8).collect();
        let p = Planes {
            width: 5,
            height: 3,
            y: &y,
            y_stride: 7,
            u: &u,
            u_stride: 4,
            v: &v,
            v_stride: 4,
            shift_x: 1,
            shift_y: 1,
        };
        let img = to_rgb(&p).unwrap();
        for row in 0..3 {
            for x in 0..5 {
                let c = (row / 2) * 4 + x / 2;
                let want = yuv_to_rgb(y[row * 7 + x], u[c], v[c]);
                assert_eq!(img.data[(row * 5 + x) * 3..][..3], want, "pixel ({x}, {row})");
            }
        }
        let short = Planes { v: &v[..5], ..p };
        assert!(to_rgb(&short).is_none(), "a chroma plane shorter than its strides say is refused");
    }
}
