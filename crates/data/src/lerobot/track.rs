//! Lookups in a demuxed video track ([`VideoTrack`], `mp4.rs`): the sample presented at a time,
//! the keyframe decoding has to start from, and one sample's coded bytes.

use std::fs::File;
use std::os::unix::fs::FileExt;
use std::path::Path;

use super::error::{LeRobotError, Result};
use super::mp4::VideoTrack;

impl VideoTrack {
    /// The sample presented at `seconds` (the nearest presentation time, within half a frame).
    pub fn sample_at(&self, seconds: f64) -> Option<usize> {
        let target = (seconds * f64::from(self.timescale)).round() as i64;
        // Presentation order equals decode order for the AV1 files LeRobot writes; search all
        // samples so files with reordering still resolve.
        let (i, best) = self.samples.iter().enumerate().min_by_key(|(_, s)| (s.pts - target).abs())?;
        let frame = self.frame_duration().max(1);
        ((best.pts - target).abs() * 2 <= frame).then_some(i)
    }

    /// Typical frame duration in timescale units (from the first two samples).
    pub fn frame_duration(&self) -> i64 {
        match self.samples.as_slice() {
            [a, b, ..] => (b.pts - a.pts).abs(),
            _ => i64::from(self.timescale),
        }
    }

    /// The last sync sample at or before sample `i`.
    pub fn keyframe_before(&self, i: usize) -> usize {
        (0..=i).rev().find(|&k| self.samples[k].sync).unwrap_or(0)
    }

    /// The coded bytes of sample `i`, read with one positioned read.
    pub fn read_sample(&self, path: &Path, f: &File, i: usize) -> Result<Vec<u8>> {
        let s = self.samples.get(i).ok_or_else(|| LeRobotError::video(path, format!("no sample {i}")))?;
        let mut buf = vec![0u8; s.size as usize];
        f.read_exact_at(&mut buf, s.offset).map_err(|e| {
            LeRobotError::video(path, format!("sample {i} at byte {} ({} bytes): {e} (truncated?)", s.offset, s.size))
        })?;
        Ok(buf)
    }
}

#[cfg(test)]
mod tests {
    use super::super::mp4::{Codec, Sample};
    use super::*;

    #[test]
    fn sample_lookup_by_time() {
        let samples = (0..10).map(|i| Sample { offset: 0, size: 1, pts: i * 512, sync: i % 2 == 0 }).collect();
        let t = VideoTrack { timescale: 10240, width: 4, height: 4, codec: Codec::Other("x".into()), samples };
        // 20 fps: frame 3 at 0.15 s.
        assert_eq!(t.sample_at(0.15), Some(3));
        assert_eq!(t.sample_at(0.151), Some(3));
        assert_eq!(t.sample_at(5.0), None);
        assert_eq!(t.keyframe_before(3), 2);
        assert_eq!(t.keyframe_before(0), 0);
    }
}
