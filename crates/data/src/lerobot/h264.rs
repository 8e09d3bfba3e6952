//! H.264 frames out of an MP4 through Cisco's OpenH264 (the `openh264` crate, built from the
//! source it ships): LeRobot writes H.264 when a dataset is recorded with `vcodec="h264"`
//! (PyAV's libx264, High profile, GOP 2 like its AV1 default).
//!
//! MP4 stores H.264 as length-prefixed NAL units with the parameter sets (SPS / PPS) in the
//! sample entry's `avcC` box; OpenH264 reads an Annex B byte stream, so each sample's NALs get
//! start codes and the parameter sets go in front of the keyframe decoding starts from.
//! Decoding runs from the last keyframe up to the wanted sample; pictures come out in
//! presentation order, so the wanted one is the output whose rank is its presentation time's
//! rank among the samples decoded (B-frame reordering included). Colour as in `av1.rs`.

use std::fs::File;
use std::path::Path;

use openh264::decoder::Decoder;
use openh264::formats::YUVSource;

use super::error::{LeRobotError, Result};
use super::mp4::{Codec, VideoTrack};
use super::yuv::{self, Planes};
use crate::format::Image;

const START: [u8; 4] = [0, 0, 0, 1];

/// The NAL length size and the parameter sets (Annex B) of an `avcC` box body. Pure function.
pub fn parse_avcc(b: &[u8]) -> Option<(usize, Vec<u8>)> {
    let nal_length_size = usize::from(b.get(4)? & 0x03) + 1;
    let mut at = 5;
    let mut sets = Vec::new();
    for mask in [0x1f, 0xff] {
        // SPS count (low 5 bits of byte 5), then after the SPS the PPS count (a whole byte).
        let n = usize::from(b.get(at)? & mask);
        at += 1;
        for _ in 0..n {
            let len = usize::from(u16::from_be_bytes([*b.get(at)?, *b.get(at + 1)?]));
            sets.extend_from_slice(&START);
            sets.extend_from_slice(b.get(at + 2..at + 2 + len)?);
            at += 2 + len;
        }
    }
    Some((nal_length_size, sets))
}

/// A sample's length-prefixed NAL units as Annex B, appended to `out`. Pure function.
pub fn to_annex_b(sample: &[u8], nal_length_size: usize, out: &mut Vec<u8>) -> std::result::Result<(), String> {
    let mut at = 0;
    while at < sample.len() {
        let head = sample.get(at..at + nal_length_size).ok_or("truncated NAL length")?;
        let len = head.iter().fold(0usize, |acc, &x| (acc << 8) | usize::from(x));
        let nal = sample.get(at + nal_length_size..at + nal_length_size + len).ok_or("NAL longer than its sample")?;
        out.extend_from_slice(&START);
        out.extend_from_slice(nal);
        at += nal_length_size + len;
    }
    Ok(())
}

fn to_rgb(path: &Path, yuv: &impl YUVSource) -> Result<Image> {
    let (w, h) = yuv.dimensions();
    let (ys, us, vs) = yuv.strides();
    let planes = Planes {
        width: w,
        height: h,
        y: yuv.y(),
        y_stride: ys,
        u: yuv.u(),
        u_stride: us,
        v: yuv.v(),
        v_stride: vs,
        shift_x: 1,
        shift_y: 1,
    };
    yuv::decoded(path, &planes)
}

/// Decodes sample `target` of an H.264 track (upright as stored).
pub fn decode_frame(path: &Path, file: &File, track: &VideoTrack, target: usize) -> Result<Image> {
    let key = track.keyframe_before(target);
    let pts = |i: usize| track.samples[i].pts;
    // The target's place in presentation order among the samples from the keyframe on.
    let rank = (key..track.samples.len())
        .take_while(|&i| i == key || !track.samples[i].sync)
        .filter(|&i| pts(i) < pts(target))
        .count();
    // A new decoder per read: reusing one across reads (even after draining it) made OpenH264
    // fail on a later keyframe of LeRobot's files, so its set-up cost is paid each time.
    let mut dec = Decoder::new().map_err(|e| LeRobotError::video(path, format!("OpenH264: {e}")))?;
    decode_with(&mut dec, path, file, track, key, target, rank)
}

/// Decodes from keyframe `key` until the picture of rank `rank` (sample `target`) comes out.
fn decode_with(
    dec: &mut Decoder,
    path: &Path,
    file: &File,
    track: &VideoTrack,
    key: usize,
    target: usize,
    rank: usize,
) -> Result<Image> {
    let Codec::H264 { nal_length_size, parameter_sets } = &track.codec else {
        return Err(LeRobotError::video(path, "not an H.264 track"));
    };
    let mut shown = 0usize;
    let mut stream = Vec::new();
    let end = track.samples.len();
    for i in key..end {
        if i > key && track.samples[i].sync {
            break;
        }
        stream.clear();
        if i == key {
            stream.extend_from_slice(parameter_sets);
        }
        let sample = track.read_sample(path, file, i)?;
        to_annex_b(&sample, *nal_length_size, &mut stream)
            .map_err(|r| LeRobotError::video(path, format!("sample {i}: {r}")))?;
        let out = dec
            .decode(&stream)
            .map_err(|e| LeRobotError::video(path, format!("sample {i}: OpenH264 cannot decode it: {e}")))?;
        if let Some(yuv) = out {
            if shown == rank {
                return to_rgb(path, &yuv);
            }
            shown += 1;
        }
    }
    let rest = dec.flush_remaining().map_err(|e| LeRobotError::video(path, format!("OpenH264 flush: {e}")))?;
    match rest.get(rank.saturating_sub(shown)) {
        Some(yuv) if rank >= shown => to_rgb(path, yuv),
        _ => Err(LeRobotError::video(
            path,
            format!(
                "OpenH264 gave {} pictures from keyframe {key}, sample {target} is picture {}",
                shown + rest.len(),
                rank + 1
            ),
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn avcc_parameter_sets_and_length_prefixed_nals_become_annex_b() {
        // version 1, profile 100, compat 0, level 30, 4-byte lengths, one SPS [7, 1], one PPS [8]
        let avcc = [1u8, 100, 0, 30, 0xff, 0xe1, 0, 2, 7, 1, 1, 0, 1, 8];
        let (n, sets) = parse_avcc(&avcc).unwrap();
        assert_eq!(n, 4);
        assert_eq!(sets, vec![0, 0, 0, 1, 7, 1, 0, 0, 0, 1, 8]);
        assert!(parse_avcc(&avcc[..9]).is_none(), "a cut SPS is refused");
        let mut out = Vec::new();
        to_annex_b(&[0, 0, 0, 2, 0x65, 9, 0, 0, 0, 1, 0x41], 4, &mut out).unwrap();
        assert_eq!(out, vec![0, 0, 0, 1, 0x65, 9, 0, 0, 0, 1, 0x41]);
        assert!(to_annex_b(&[0, 0, 0, 5, 0x65], 4, &mut Vec::new()).is_err());
        assert!(to_annex_b(&[0, 0], 4, &mut Vec::new()).is_err());
    }
}
