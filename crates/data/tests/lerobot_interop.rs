//! Interop with the real LeRobot library (`lerobot` from PyPI in `.venv-lerobot`, made by
//! scripts/setup_lerobot.sh, which scripts/test.sh runs). Both directions:
//! - LeRobot's own writer (`LeRobotDataset.create` / `add_frame` / `save_episode`) makes a small
//!   dataset, PNG frames in parquet, AV1 MP4 video (its default) or H.264 MP4; our reader opens
//!   it and must give the frames, actions, states and tasks LeRobot itself decodes
//!   (python/lerobot_interop.py dumps them).
//! - Our writer's export is opened by `LeRobotDataset`; what LeRobot reads must equal what we
//!   wrote (frames exactly: PNG is lossless), and its `meta/stats.json` must load.
//!
//! `#[ignore]`d for a plain `cargo test` (the venv is ~8 GB); `scripts/test.sh` runs them with
//! `--include-ignored`, and a missing venv then fails with the setup instruction, never skips.

mod lerobot_support;

use std::path::{Path, PathBuf};
use std::process::Command;

use data::format::Image;
use data::lerobot::{Camera, Dataset, Mapping};
use serde_json::Value;

const CAMS: [&str; 2] = ["observation.images.image", "observation.images.image2"];

fn venv() -> PathBuf {
    let v = std::env::var_os("VLA_LEROBOT_VENV")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../../.venv-lerobot"));
    assert!(
        v.join("bin/python").exists(),
        "no LeRobot venv at {} (bin/python missing): run scripts/setup_lerobot.sh, or set VLA_LEROBOT_VENV",
        v.display()
    );
    v
}

/// Runs python/lerobot_interop.py with `args` in the LeRobot venv; panics with its output on failure.
fn lerobot(args: &[&str]) {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/python/lerobot_interop.py");
    let out = Command::new(venv().join("bin/python"))
        .arg(&script)
        .args(args)
        .env("HF_HUB_OFFLINE", "1")
        .env("HF_DATASETS_OFFLINE", "1")
        .env("HF_HOME", std::env::temp_dir().join("vla-lerobot-hf-home"))
        .env("OMP_NUM_THREADS", "1")
        .output()
        .expect("start the LeRobot venv's python");
    assert!(
        out.status.success(),
        "lerobot_interop.py {args:?} failed:\n{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

/// What LeRobotDataset returned, item by item (index order), with its frames.
struct Dump {
    meta: Value,
    /// Per item, per camera present: the HWC uint8 frame.
    frames: Vec<Vec<Image>>,
}

fn load_dump(base: &Path) -> Dump {
    let meta: Value = serde_json::from_str(&std::fs::read_to_string(base.with_extension("json")).unwrap()).unwrap();
    let raw = std::fs::read(base.with_extension("frames")).unwrap();
    let mut at = 0usize;
    let mut frames = Vec::new();
    for it in meta["items"].as_array().unwrap() {
        let mut cams = Vec::new();
        for cam in CAMS {
            let Some(shape) = it.get(cam) else { continue };
            let s: Vec<usize> = shape.as_array().unwrap().iter().map(|v| v.as_u64().unwrap() as usize).collect();
            let (h, w) = (s[0], s[1]);
            assert_eq!(s[2], 3);
            cams.push(Image::new(h, w, raw[at..at + h * w * 3].to_vec()).unwrap());
            at += h * w * 3;
        }
        frames.push(cams);
    }
    assert_eq!(at, raw.len(), "frame dump length");
    Dump { meta, frames }
}

fn floats(v: &Value) -> Vec<f32> {
    v.as_array().unwrap().iter().map(|x| x.as_f64().unwrap() as f32).collect()
}

/// Largest and mean absolute channel difference of two frames of one size.
fn diff(a: &Image, b: &Image) -> (u8, f64) {
    assert_eq!((a.h, a.w), (b.h, b.w));
    let mut max = 0u8;
    let mut sum = 0u64;
    for (x, y) in a.data.iter().zip(&b.data) {
        let d = x.abs_diff(*y);
        max = max.max(d);
        sum += u64::from(d);
    }
    (max, sum as f64 / a.data.len() as f64)
}

/// Compares our reader on `root` with LeRobot's dump, item by item; frames within `tol_max`
/// (largest channel difference) and `tol_mean`. Returns the worst (max, mean) seen.
fn compare(root: &Path, dump: &Dump, tol_max: u8, tol_mean: f64) -> (u8, f64) {
    let d = Dataset::open(root, &Mapping::default()).unwrap();
    let items = dump.meta["items"].as_array().unwrap();
    let total: usize = d.episodes().iter().map(|e| e.len).sum();
    assert_eq!(items.len(), total, "frame count");
    assert_eq!(dump.meta["num_episodes"].as_u64().unwrap() as usize, d.episodes().len());
    let mut worst = (0u8, 0f64);
    for (k, it) in items.iter().enumerate() {
        let ep = it["episode_index"].as_u64().unwrap() as usize;
        let t = it["frame_index"].as_u64().unwrap() as usize;
        let i = d.episodes().iter().position(|e| e.index == ep).unwrap();
        assert_eq!(d.episodes()[i].task, it["task"].as_str().unwrap(), "item {k} task");
        assert_eq!(d.actions(i)[t].to_vec(), floats(&it["action"]), "item {k} action");
        assert_eq!(d.states(i)[t].to_vec(), floats(&it["state"]), "item {k} state");
        for (c, cam) in [Camera::Agentview, Camera::Wrist].into_iter().enumerate() {
            let ours = d.frame(i, t, cam).unwrap();
            let (mx, mean) = diff(&ours, &dump.frames[k][c]);
            assert!(
                mx <= tol_max && mean <= tol_mean,
                "item {k} (episode {ep} frame {t}) camera {c}: max {mx}, mean {mean:.3}"
            );
            worst = (worst.0.max(mx), worst.1.max(mean));
        }
    }
    worst
}

#[test]
#[ignore = "needs scripts/setup_lerobot.sh (LeRobot venv)"]
fn lerobot_image_dataset_reads_like_lerobot_dataset() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ds");
    let dump = dir.path().join("dump");
    lerobot(&["write", root.to_str().unwrap(), dump.to_str().unwrap(), "image"]);
    let dump = load_dump(&dump);
    // PNG is lossless, so frames, like actions and states, are equal.
    let worst = compare(&root, &dump, 0, 0.0);
    println!("image variant: {} items, worst frame difference max {} mean {:.3}", dump.frames.len(), worst.0, worst.1);
}

#[test]
#[ignore = "needs scripts/setup_lerobot.sh (LeRobot venv)"]
fn lerobot_av1_video_dataset_reads_like_lerobot_dataset() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ds");
    let dump = dir.path().join("dump");
    lerobot(&["write", root.to_str().unwrap(), dump.to_str().unwrap(), "video"]);
    let info: Value = serde_json::from_str(&std::fs::read_to_string(root.join("meta/info.json")).unwrap()).unwrap();
    assert_eq!(info["features"][CAMS[0]]["dtype"], "video");
    assert_eq!(info["features"][CAMS[0]]["info"]["video.codec"], "av1", "{}", info["features"][CAMS[0]]);
    let dump = load_dump(&dump);
    // Both decode the same AV1 bitstream; only the YUV→RGB conversion (and chroma upsampling)
    // differ between dav1d + ours and PyAV's swscale.
    let worst = compare(&root, &dump, 6, 1.5);
    println!("AV1 variant: {} items, worst frame difference max {} mean {:.3}", dump.frames.len(), worst.0, worst.1);
}

#[test]
#[ignore = "needs scripts/setup_lerobot.sh (LeRobot venv)"]
fn lerobot_h264_video_dataset_reads_like_lerobot_dataset() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ds");
    let dump = dir.path().join("dump");
    lerobot(&["write", root.to_str().unwrap(), dump.to_str().unwrap(), "h264"]);
    let info: Value = serde_json::from_str(&std::fs::read_to_string(root.join("meta/info.json")).unwrap()).unwrap();
    assert_eq!(info["features"][CAMS[0]]["info"]["video.codec"], "h264", "{}", info["features"][CAMS[0]]);
    let dump = load_dump(&dump);
    // OpenH264 and PyAV's FFmpeg decode the same bitstream (H.264 decoding is bit-exact by the
    // standard); the YUV→RGB conversion differs as for AV1.
    let worst = compare(&root, &dump, 6, 1.5);
    println!("H.264 variant: {} items, worst frame difference max {} mean {:.3}", dump.frames.len(), worst.0, worst.1);
}

#[test]
#[ignore = "needs scripts/setup_lerobot.sh (LeRobot venv)"]
fn our_export_opens_in_lerobot_dataset() {
    use lerobot_support::*;
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ours");
    let n = 4;
    write(&root, n);
    let dump = dir.path().join("dump");
    lerobot(&["dump", root.to_str().unwrap(), dump.to_str().unwrap()]);
    let dump = load_dump(&dump);
    assert_eq!(dump.meta["codebase_version"], "v3.0");
    assert_eq!(dump.meta["num_episodes"], n);
    assert_eq!(dump.meta["num_frames"], (0..n).map(len).sum::<usize>());
    let stats: Vec<&str> = dump.meta["stats_keys"].as_array().unwrap().iter().map(|v| v.as_str().unwrap()).collect();
    for k in ["action", "observation.state", CAMS[0], CAMS[1]] {
        assert!(stats.contains(&k), "LeRobot's meta.stats lacks {k}: {stats:?}");
    }
    let items = dump.meta["items"].as_array().unwrap();
    for (k, it) in items.iter().enumerate() {
        let ep = it["episode_index"].as_u64().unwrap() as usize;
        let t = it["frame_index"].as_u64().unwrap() as usize;
        assert_eq!(it["task"], TASKS[ep % 2], "item {k}");
        let a: Vec<f32> = (0..7).map(|j| action(ep, t, j)).collect();
        let s: Vec<f32> = (0..8).map(|j| state(ep, t, j)).collect();
        assert_eq!(floats(&it["action"]), a, "item {k} action");
        assert_eq!(floats(&it["state"]), s, "item {k} state");
        assert_eq!(dump.frames[k][0], frame(0, ep, t), "item {k} agentview");
        assert_eq!(dump.frames[k][1], frame(1, ep, t), "item {k} wrist");
    }
}
