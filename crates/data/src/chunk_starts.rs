//! Which frames of a demo may start a training sample, given that a sample's target is the chunk
//! of the next K actions ([`crate::loader::action_window`], which repeats a demo's last action
//! past its end).
//!
//! For an original demo the repeat is right: its last action is the hold that ends the task, so
//! the padded chunk teaches "stay put". An APA-augmented demo (paper §IV, Step 2) is only the
//! approach phase: it ends at the pre-grasp pose with the gripper open, where the original demos
//! go on to close. Its last action is a motion towards the object, so a chunk started in its
//! last K−1 frames and padded with it teaches "keep moving, gripper open" exactly where the
//! originals teach "close": a candidate cause of APA policies that hover by the object until the
//! step limit. [`AugmentedChunks::Inside`] tests that explanation with the smallest change: an
//! augmented demo's samples start only where the whole chunk lies inside the segment (its last
//! K−1 frames still appear as later actions of earlier chunks). [`AugmentedChunks::Pad`] is the
//! paper's recipe as written: every frame starts a sample.
use serde::{Deserialize, Serialize};

/// Where the samples of an augmented (approach-only) demo start.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum AugmentedChunks {
    /// Every frame; chunks past the segment's end repeat its last action.
    #[default]
    Pad,
    /// Only frames whose K-action chunk ends inside the segment.
    Inside,
}

/// How many leading frames of a demo of `len` frames start samples: all of them for an original
/// demo or under [`AugmentedChunks::Pad`]; under [`AugmentedChunks::Inside`] an augmented demo
/// keeps `len − (chunk − 1)` (at least one, so a segment shorter than a chunk still contributes
/// its first frame).
pub fn sample_frames(len: usize, chunk: usize, augmented: bool, rule: AugmentedChunks) -> usize {
    match (augmented, rule) {
        (true, AugmentedChunks::Inside) if len > 0 => len.saturating_sub(chunk.max(1) - 1).max(1),
        _ => len,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::loader::action_window;

    #[test]
    fn originals_and_the_pad_rule_keep_every_frame() {
        for chunk in [1, 4, 8] {
            assert_eq!(sample_frames(100, chunk, false, AugmentedChunks::Inside), 100);
            assert_eq!(sample_frames(100, chunk, true, AugmentedChunks::Pad), 100);
        }
        assert_eq!(sample_frames(0, 8, true, AugmentedChunks::Inside), 0);
    }

    #[test]
    fn inside_keeps_exactly_the_starts_whose_chunk_repeats_nothing() {
        // Distinct actions, so a repeated last action shows as an equal pair at the chunk's end.
        let actions: Vec<u32> = (0..30).collect();
        for chunk in [1, 2, 8] {
            let n = sample_frames(actions.len(), chunk, true, AugmentedChunks::Inside);
            for t in 0..actions.len() {
                let w = action_window(&actions, t, chunk);
                let padded = w.windows(2).any(|p| p[0] == p[1]);
                assert_eq!(t < n, !padded, "chunk {chunk}, start {t}");
            }
        }
        // A segment shorter than a chunk keeps its first frame.
        assert_eq!(sample_frames(5, 8, true, AugmentedChunks::Inside), 1);
    }

    #[test]
    fn the_rule_reads_as_lowercase_words() {
        #[derive(Deserialize)]
        struct W {
            r: AugmentedChunks,
        }
        let read = |v: &str| serde_json::from_str::<W>(&format!(r#"{{"r": "{v}"}}"#)).map(|w| w.r);
        assert_eq!(read("inside").unwrap(), AugmentedChunks::Inside);
        assert_eq!(read("pad").unwrap(), AugmentedChunks::Pad);
        assert!(read("mask").is_err());
    }
}
