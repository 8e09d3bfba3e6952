//! `--save-video N`: the first N episodes of each task as animated GIFs of the agentview camera,
//! for looking at what a policy does (one frame every 2 control steps, i.e. 10 fps real time).
use super::error::{EvalError, Result};
use std::path::Path;

/// Control steps between two video frames.
pub const FRAME_STRIDE: usize = 2;

/// Writes square RGB frames (`size` x `size` x 3 each) as a looping GIF, atomically.
pub fn write_gif(path: &Path, frames: &[Vec<u8>], size: usize, delay_cs: u16) -> Result<()> {
    let fail = |m: String| EvalError::Plot { path: path.to_path_buf(), message: m };
    let side = u16::try_from(size).map_err(|_| fail(format!("frame size {size} too large for a GIF")))?;
    if frames.is_empty() {
        return Err(fail("no frames".into()));
    }
    let tmp = path.with_extension("gif.tmp");
    {
        let file = std::fs::File::create(&tmp).map_err(EvalError::io(&tmp))?;
        let mut enc =
            gif::Encoder::new(std::io::BufWriter::new(file), side, side, &[]).map_err(|e| fail(e.to_string()))?;
        enc.set_repeat(gif::Repeat::Infinite).map_err(|e| fail(e.to_string()))?;
        for (i, f) in frames.iter().enumerate() {
            if f.len() != size * size * 3 {
                return Err(fail(format!("frame {i} has {} bytes, expected {}", f.len(), size * size * 3)));
            }
            let mut frame = gif::Frame::from_rgb_speed(side, side, f, 10);
            frame.delay = delay_cs;
            enc.write_frame(&frame).map_err(|e| fail(e.to_string()))?;
        }
    }
    std::fs::rename(&tmp, path).map_err(EvalError::io(path))
}

/// File-name-safe episode video name.
pub fn video_name(task_name: &str, seed: u64, episode: usize, success: bool) -> String {
    let short: String = task_name.chars().take(60).collect();
    format!("{short}_s{seed}_e{episode:02}_{}.gif", if success { "success" } else { "fail" })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gif_round_trip() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("a.gif");
        let frames: Vec<Vec<u8>> =
            (0..3).map(|k| (0..16 * 16 * 3).map(|i| ((i * 7 + k * 40) % 256) as u8).collect()).collect();
        write_gif(&p, &frames, 16, 10).unwrap();
        let mut opts = gif::DecodeOptions::new();
        opts.set_color_output(gif::ColorOutput::RGBA);
        let mut dec = opts.read_info(std::fs::File::open(&p).unwrap()).unwrap();
        let mut n = 0;
        while let Some(f) = dec.read_next_frame().unwrap() {
            assert_eq!((f.width, f.height), (16, 16));
            n += 1;
        }
        assert_eq!(n, 3);
        assert!(write_gif(&p, &[vec![0u8; 5]], 16, 10).is_err());
        assert!(video_name("put_the_bowl", 1, 3, true).ends_with("_s1_e03_success.gif"));
    }
}
