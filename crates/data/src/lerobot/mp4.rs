//! A minimal MP4 (ISO BMFF) demuxer: the first video track's codec configuration and its sample
//! table (file offset, size, presentation time, sync flag of every sample), so one frame can be
//! read without touching the rest of the file. LeRobot's MP4s are written by ffmpeg / PyAV:
//! non-fragmented, `moov` with one video track, AV1 (`av01` + `av1C`) by default or H.264
//! (`avc1` + `avcC`).
//!
//! Boxes read: `moov/trak/mdia/{mdhd,hdlr,minf/stbl/{stsd,stts,ctts,stss,stsz,stsc,stco,co64}}`
//! and `trak/edts/elst` (its first media time shifts presentation times, as players do).

use std::fs::File;
use std::io::{Read, Seek, SeekFrom};
use std::path::Path;

use super::error::{LeRobotError, Result};

/// The video codec of a track.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Codec {
    /// AV1 with the configuration OBUs of its `av1C` box (usually the sequence header).
    Av1 { config_obus: Vec<u8> },
    /// H.264 (`avc1` / `avc3`): NAL length size and the `avcC` parameter sets as Annex B.
    H264 { nal_length_size: usize, parameter_sets: Vec<u8> },
    /// Any other sample entry (fourcc), which this reader cannot decode.
    Other(String),
}

/// One coded frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Sample {
    pub offset: u64,
    pub size: u32,
    /// Presentation time in track timescale units.
    pub pts: i64,
    pub sync: bool,
}

/// The first video track of a file.
#[derive(Debug, Clone)]
pub struct VideoTrack {
    pub timescale: u32,
    pub width: u16,
    pub height: u16,
    pub codec: Codec,
    /// Samples in decode order.
    pub samples: Vec<Sample>,
}

struct Cursor<'a> {
    d: &'a [u8],
    at: usize,
}

impl<'a> Cursor<'a> {
    fn new(d: &'a [u8]) -> Self {
        Self { d, at: 0 }
    }
    fn take(&mut self, n: usize) -> Option<&'a [u8]> {
        let s = self.d.get(self.at..self.at.checked_add(n)?)?;
        self.at += n;
        Some(s)
    }
    fn u8(&mut self) -> Option<u8> {
        self.take(1).map(|b| b[0])
    }
    fn u16(&mut self) -> Option<u16> {
        self.take(2).map(|b| u16::from_be_bytes([b[0], b[1]]))
    }
    fn u32(&mut self) -> Option<u32> {
        self.take(4).map(|b| u32::from_be_bytes([b[0], b[1], b[2], b[3]]))
    }
    fn u64(&mut self) -> Option<u64> {
        self.take(8).map(|b| u64::from_be_bytes(b.try_into().unwrap_or([0; 8])))
    }
}

/// Child boxes of a box body: (fourcc, body).
fn children(body: &[u8]) -> Vec<([u8; 4], &[u8])> {
    let mut out = Vec::new();
    let mut c = Cursor::new(body);
    while c.at + 8 <= body.len() {
        let start = c.at;
        let (Some(size), Some(kind)) = (c.u32(), c.take(4)) else { break };
        let mut header = 8usize;
        let size = match size {
            1 => match c.u64() {
                Some(s) => {
                    header = 16;
                    s as usize
                }
                None => break,
            },
            0 => body.len() - start,
            s => s as usize,
        };
        if size < header || start + size > body.len() {
            break;
        }
        let mut k = [0u8; 4];
        k.copy_from_slice(kind);
        out.push((k, &body[start + header..start + size]));
        c.at = start + size;
    }
    out
}

fn child<'a>(body: &'a [u8], kind: &[u8; 4]) -> Option<&'a [u8]> {
    children(body).into_iter().find(|(k, _)| k == kind).map(|(_, b)| b)
}

/// Finds the top-level `moov` box and returns its body, reading only box headers before it.
fn read_moov(path: &Path, f: &mut File) -> Result<Vec<u8>> {
    let len = f.metadata().map_err(|e| LeRobotError::io(path, e))?.len();
    let mut pos = 0u64;
    while pos + 8 <= len {
        f.seek(SeekFrom::Start(pos)).map_err(|e| LeRobotError::io(path, e))?;
        let mut h = [0u8; 16];
        f.read_exact(&mut h[..8]).map_err(|e| LeRobotError::io(path, e))?;
        let mut size = u64::from(u32::from_be_bytes([h[0], h[1], h[2], h[3]]));
        let mut header = 8u64;
        if size == 1 {
            f.read_exact(&mut h[8..16]).map_err(|e| LeRobotError::io(path, e))?;
            size = u64::from_be_bytes(h[8..16].try_into().unwrap_or([0; 8]));
            header = 16;
        } else if size == 0 {
            size = len - pos;
        }
        if size < header || pos + size > len {
            return Err(LeRobotError::video(
                path,
                format!("box at byte {pos} runs past the end of the file (truncated?)"),
            ));
        }
        if &h[4..8] == b"moov" {
            let mut body = vec![0u8; (size - header) as usize];
            f.read_exact(&mut body).map_err(|e| LeRobotError::io(path, e))?;
            return Ok(body);
        }
        pos += size;
    }
    Err(LeRobotError::video(path, "no 'moov' box: not an MP4 file, truncated, or fragmented (not supported)"))
}

fn bad(path: &Path, what: &str) -> LeRobotError {
    LeRobotError::video(path, format!("malformed MP4: {what}"))
}

/// Reads the first video track of `path`.
pub fn open(path: &Path) -> Result<VideoTrack> {
    if !path.is_file() {
        return Err(LeRobotError::Missing { path: path.into(), what: "video file".into() });
    }
    let mut f = File::open(path).map_err(|e| LeRobotError::io(path, e))?;
    let moov = read_moov(path, &mut f)?;
    for (kind, trak) in children(&moov) {
        if &kind != b"trak" {
            continue;
        }
        let Some(mdia) = child(trak, b"mdia") else { continue };
        let is_video = child(mdia, b"hdlr").is_some_and(|h| h.get(8..12) == Some(b"vide"));
        if !is_video {
            continue;
        }
        return parse_track(path, trak, mdia);
    }
    Err(LeRobotError::video(path, "no video track"))
}

fn full_box(b: &[u8]) -> Cursor<'_> {
    let mut c = Cursor::new(b);
    c.at = 4; // version + flags
    c
}

fn parse_track(path: &Path, trak: &[u8], mdia: &[u8]) -> Result<VideoTrack> {
    let mdhd = child(mdia, b"mdhd").ok_or_else(|| bad(path, "no mdhd"))?;
    let timescale = {
        let mut c = Cursor::new(mdhd);
        let version = c.u8().ok_or_else(|| bad(path, "mdhd"))?;
        c.at = if version == 1 { 4 + 16 } else { 4 + 8 };
        c.u32().ok_or_else(|| bad(path, "mdhd timescale"))?
    };
    if timescale == 0 {
        return Err(bad(path, "timescale 0"));
    }
    let stbl = child(mdia, b"minf").and_then(|m| child(m, b"stbl")).ok_or_else(|| bad(path, "no stbl"))?;
    let stsd = child(stbl, b"stsd").ok_or_else(|| bad(path, "no stsd"))?;
    let (codec, width, height) = sample_entry(path, stsd)?;

    // Decode times (stts).
    let mut dts = Vec::new();
    {
        let mut c = full_box(child(stbl, b"stts").ok_or_else(|| bad(path, "no stts"))?);
        let n = c.u32().ok_or_else(|| bad(path, "stts"))?;
        let mut t = 0i64;
        for _ in 0..n {
            let (count, delta) = (c.u32().ok_or_else(|| bad(path, "stts"))?, c.u32().ok_or_else(|| bad(path, "stts"))?);
            for _ in 0..count {
                dts.push(t);
                t += i64::from(delta);
            }
        }
    }
    let n = dts.len();
    // Sizes (stsz).
    let sizes: Vec<u32> = {
        let mut c = full_box(child(stbl, b"stsz").ok_or_else(|| bad(path, "no stsz"))?);
        let fixed = c.u32().ok_or_else(|| bad(path, "stsz"))?;
        let count = c.u32().ok_or_else(|| bad(path, "stsz"))? as usize;
        if fixed != 0 {
            vec![fixed; count]
        } else {
            (0..count).map(|_| c.u32().ok_or_else(|| bad(path, "stsz entries"))).collect::<Result<_>>()?
        }
    };
    if sizes.len() != n {
        return Err(bad(path, &format!("{} sizes for {n} samples", sizes.len())));
    }
    // Chunk offsets (stco / co64) and samples per chunk (stsc).
    let chunk_offsets: Vec<u64> = if let Some(b) = child(stbl, b"stco") {
        let mut c = full_box(b);
        let k = c.u32().ok_or_else(|| bad(path, "stco"))?;
        (0..k).map(|_| c.u32().map(u64::from).ok_or_else(|| bad(path, "stco entries"))).collect::<Result<_>>()?
    } else {
        let mut c = full_box(child(stbl, b"co64").ok_or_else(|| bad(path, "no stco / co64"))?);
        let k = c.u32().ok_or_else(|| bad(path, "co64"))?;
        (0..k).map(|_| c.u64().ok_or_else(|| bad(path, "co64 entries"))).collect::<Result<_>>()?
    };
    let stsc: Vec<(u32, u32)> = {
        let mut c = full_box(child(stbl, b"stsc").ok_or_else(|| bad(path, "no stsc"))?);
        let k = c.u32().ok_or_else(|| bad(path, "stsc"))?;
        (0..k)
            .map(|_| {
                let first = c.u32().ok_or_else(|| bad(path, "stsc"))?;
                let per = c.u32().ok_or_else(|| bad(path, "stsc"))?;
                c.u32().ok_or_else(|| bad(path, "stsc"))?;
                Ok((first, per))
            })
            .collect::<Result<_>>()?
    };
    let mut offsets = Vec::with_capacity(n);
    for (ci, &base) in chunk_offsets.iter().enumerate() {
        let chunk_no = ci as u32 + 1;
        let per = stsc.iter().rev().find(|(first, _)| *first <= chunk_no).map_or(0, |e| e.1);
        let mut o = base;
        for _ in 0..per {
            if offsets.len() == n {
                break;
            }
            offsets.push(o);
            o += u64::from(sizes[offsets.len() - 1]);
        }
    }
    if offsets.len() != n {
        return Err(bad(path, &format!("chunk table covers {} of {n} samples", offsets.len())));
    }
    // Composition offsets (ctts), sync samples (stss), edit list shift (elst).
    let mut cts = vec![0i64; n];
    if let Some(b) = child(stbl, b"ctts") {
        let mut c = Cursor::new(b);
        let version = c.u8().ok_or_else(|| bad(path, "ctts"))?;
        c.at = 4;
        let k = c.u32().ok_or_else(|| bad(path, "ctts"))?;
        let mut i = 0usize;
        for _ in 0..k {
            let count = c.u32().ok_or_else(|| bad(path, "ctts"))?;
            let raw = c.u32().ok_or_else(|| bad(path, "ctts"))?;
            let off = if version == 1 { i64::from(raw as i32) } else { i64::from(raw) };
            for _ in 0..count {
                if let Some(x) = cts.get_mut(i) {
                    *x = off;
                }
                i += 1;
            }
        }
    }
    let sync: Option<Vec<u32>> = child(stbl, b"stss")
        .map(|b| {
            let mut c = full_box(b);
            let k = c.u32().ok_or_else(|| bad(path, "stss"))?;
            (0..k).map(|_| c.u32().ok_or_else(|| bad(path, "stss"))).collect::<Result<Vec<_>>>()
        })
        .transpose()?;
    let shift = child(trak, b"edts").and_then(|e| child(e, b"elst")).and_then(|b| {
        let mut c = Cursor::new(b);
        let version = c.u8()?;
        c.at = 4;
        let k = c.u32()?;
        for _ in 0..k {
            let (_dur, media_time) = if version == 1 {
                (c.u64()?, c.u64()? as i64)
            } else {
                (u64::from(c.u32()?), i64::from(c.u32()? as i32))
            };
            c.take(4)?;
            // An empty edit (media time -1) delays the start; the first real edit says where the
            // presentation starts in media time.
            if media_time >= 0 {
                return Some(media_time);
            }
        }
        None
    });
    let shift = shift.unwrap_or(0);
    let samples = (0..n)
        .map(|i| Sample {
            offset: offsets[i],
            size: sizes[i],
            pts: dts[i] + cts[i] - shift,
            sync: sync.as_ref().is_none_or(|s| s.binary_search(&(i as u32 + 1)).is_ok()),
        })
        .collect();
    Ok(VideoTrack { timescale, width, height, codec, samples })
}

/// The codec of the first sample entry of `stsd`, with the frame size it declares.
fn sample_entry(path: &Path, stsd: &[u8]) -> Result<(Codec, u16, u16)> {
    let entries = stsd.get(8..).ok_or_else(|| bad(path, "stsd"))?;
    let (kind, body) = children(entries).into_iter().next().ok_or_else(|| bad(path, "empty stsd"))?;
    // VisualSampleEntry: 6 reserved + 2 data ref index + 16 pre-defined/reserved, then width,
    // height, ..., 78 bytes before its child boxes.
    let mut c = Cursor::new(body);
    c.at = 24;
    let width = c.u16().ok_or_else(|| bad(path, "sample entry"))?;
    let height = c.u16().ok_or_else(|| bad(path, "sample entry"))?;
    let boxes = body.get(78..).unwrap_or_default();
    let codec = match &kind {
        // av1C: 4 bytes of fields, then the configuration OBUs.
        b"av01" => Codec::Av1 {
            config_obus: child(boxes, b"av1C")
                .ok_or_else(|| bad(path, "av01 without av1C"))?
                .get(4..)
                .unwrap_or_default()
                .to_vec(),
        },
        b"avc1" | b"avc3" => {
            let config = child(boxes, b"avcC").ok_or_else(|| bad(path, "avc1 without avcC"))?;
            let (nal_length_size, parameter_sets) = super::h264::parse_avcc(config).ok_or_else(|| bad(path, "avcC"))?;
            Codec::H264 { nal_length_size, parameter_sets }
        }
        _ => Codec::Other(String::from_utf8_lossy(&kind).to_string()),
    };
    Ok((codec, width, height))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn boxed(kind: &[u8; 4], body: &[u8]) -> Vec<u8> {
        let mut v = ((body.len() + 8) as u32).to_be_bytes().to_vec();
        v.extend_from_slice(kind);
        v.extend_from_slice(body);
        v
    }

    #[test]
    fn children_walk_sizes_and_stop_at_a_short_box() {
        let mut d = boxed(b"free", &[1, 2, 3]);
        d.extend(boxed(b"moov", &boxed(b"trak", &[])));
        let c = children(&d);
        assert_eq!(c.len(), 2);
        assert_eq!(&c[1].0, b"moov");
        assert_eq!(children(c[1].1)[0].0, *b"trak");
        // A box claiming more bytes than are left ends the walk instead of reading past the end.
        let mut t = d.clone();
        t.extend_from_slice(&[0, 0, 1, 0, b'm', b'd', b'a', b't', 9]);
        assert_eq!(children(&t).len(), 2);
    }
}
