//! AV1 frames out of an MP4 through dav1d (libdav1d, Debian's 1.0): decode from the last
//! keyframe up to the wanted sample, then convert the 8-bit 4:2:0 picture to RGB.
//!
//! Colour: LeRobot encodes RGB frames to `yuv420p` with ffmpeg's defaults, which tag no matrix
//! and use BT.601 limited range; PyAV / torchvision decode back with the same matrix, so this
//! does too (integer arithmetic as in swscale's C path, within ±1 of it). LeRobot's default GOP
//! is 2 frames, so a random frame costs one or two decoded frames.

use std::fs::File;
use std::path::Path;

use dav1d::{Decoder, PixelLayout, PlanarImageComponent, Settings};

use super::error::{LeRobotError, Result};
use super::mp4::{Codec, VideoTrack};
use crate::format::Image;

/// BT.601 limited-range YUV to RGB, one pixel. Pure function.
pub fn yuv_to_rgb(y: u8, u: u8, v: u8) -> [u8; 3] {
    let c = (i32::from(y) - 16) * 298;
    let d = i32::from(u) - 128;
    let e = i32::from(v) - 128;
    let clamp = |x: i32| ((x + 128) >> 8).clamp(0, 255) as u8;
    [clamp(c + 409 * e), clamp(c - 100 * d - 208 * e), clamp(c + 516 * d)]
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

fn picture_to_rgb(path: &Path, pic: &dav1d::Picture) -> Result<Image> {
    if pic.bit_depth() != 8 {
        return Err(LeRobotError::video(path, format!("{}-bit video is not supported (8-bit only)", pic.bit_depth())));
    }
    let (w, h) = (pic.width() as usize, pic.height() as usize);
    let (sx, sy) = match pic.pixel_layout() {
        PixelLayout::I420 => (1, 1),
        PixelLayout::I422 => (1, 0),
        PixelLayout::I444 => (0, 0),
        PixelLayout::I400 => {
            return Err(LeRobotError::video(path, "monochrome AV1 is not supported"));
        }
    };
    let yp = pic.plane(PlanarImageComponent::Y);
    let up = pic.plane(PlanarImageComponent::U);
    let vp = pic.plane(PlanarImageComponent::V);
    let ys = pic.stride(PlanarImageComponent::Y) as usize;
    let cs = pic.stride(PlanarImageComponent::U) as usize;
    let mut data = vec![0u8; w * h * 3];
    for (row, out) in data.chunks_exact_mut(w * 3).enumerate() {
        let yr = &yp[row * ys..row * ys + w];
        let cr = (row >> sy) * cs;
        for (x, px) in out.chunks_exact_mut(3).enumerate() {
            let c = cr + (x >> sx);
            px.copy_from_slice(&yuv_to_rgb(yr[x], up[c], vp[c]));
        }
    }
    Ok(Image { h, w, data })
}

/// Decodes sample `target` of an AV1 track (upright as stored).
pub fn decode_frame(path: &Path, file: &File, track: &VideoTrack, target: usize) -> Result<Image> {
    let Codec::Av1 { config_obus } = &track.codec else {
        return Err(LeRobotError::video(path, "not an AV1 track"));
    };
    let mut s = Settings::new();
    s.set_n_threads(1);
    s.set_max_frame_delay(1);
    let mut dec = Decoder::with_settings(&s).map_err(|e| LeRobotError::video(path, format!("dav1d: {e:?}")))?;
    let key = track.keyframe_before(target);
    let mut shown = 0usize;
    let need = target - key + 1;
    for i in key..=target {
        let mut buf = track.read_sample(path, file, i)?;
        if i == key && !config_obus.is_empty() {
            let mut with = config_obus.clone();
            with.append(&mut buf);
            buf = with;
        }
        let mut sent = dec.send_data(buf, None, None, None);
        loop {
            match sent {
                Ok(()) => break,
                Err(dav1d::Error::Again) => {
                    if let Ok(p) = dec.get_picture() {
                        shown += 1;
                        if shown == need {
                            return picture_to_rgb(path, &p);
                        }
                    }
                    sent = dec.send_pending_data();
                }
                Err(e) => return Err(LeRobotError::video(path, format!("sample {i}: dav1d cannot decode it: {e:?}"))),
            }
        }
        loop {
            match dec.get_picture() {
                Ok(p) => {
                    shown += 1;
                    if shown == need {
                        return picture_to_rgb(path, &p);
                    }
                }
                Err(dav1d::Error::Again) => break,
                Err(e) => return Err(LeRobotError::video(path, format!("sample {i}: dav1d: {e:?}"))),
            }
        }
    }
    dec.flush();
    Err(LeRobotError::video(path, format!("dav1d produced {shown} of {need} frames up to sample {target}")))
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
}
