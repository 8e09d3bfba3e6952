//! AV1 frames out of an MP4 through dav1d (libdav1d, Debian's 1.0): decode from the last
//! keyframe up to the wanted sample, then convert the 8-bit 4:2:0 picture to RGB.
//!
//! Colour: LeRobot encodes RGB frames to `yuv420p` with ffmpeg's defaults, which tag no matrix
//! and use BT.601 limited range; PyAV / torchvision decode back with the same matrix, so this
//! does too (`yuv.rs`). LeRobot's default GOP is 2 frames, so a random frame costs one or two
//! decoded frames.

use std::fs::File;
use std::path::Path;

use dav1d::{Decoder, PixelLayout, PlanarImageComponent, Settings};

use super::error::{LeRobotError, Result};
use super::mp4::{Codec, VideoTrack};
use super::yuv::{self, Planes};
use crate::format::Image;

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
    let (yp, up, vp) =
        (pic.plane(PlanarImageComponent::Y), pic.plane(PlanarImageComponent::U), pic.plane(PlanarImageComponent::V));
    let planes = Planes {
        width: w,
        height: h,
        y: &yp,
        y_stride: pic.stride(PlanarImageComponent::Y) as usize,
        u: &up,
        u_stride: pic.stride(PlanarImageComponent::U) as usize,
        v: &vp,
        v_stride: pic.stride(PlanarImageComponent::V) as usize,
        shift_x: sx,
        shift_y: sy,
    };
    yuv::decoded(path, &planes)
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
