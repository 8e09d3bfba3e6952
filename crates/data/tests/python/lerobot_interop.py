"""LeRobot's side of the interop tests (crates/data/tests/lerobot_interop.rs), run by the LeRobot
venv (scripts/setup_lerobot.sh), never by the project's own code.

write OUT DUMP image|video|h264
                             LeRobot's own writer makes a small dataset at OUT (frames from the
                             formula below, as PNG in parquet, AV1 MP4 with LeRobot's default
                             codec, or H.264 MP4 with vcodec="h264", PyAV's libx264); then LeRobotDataset reads it back and DUMP gets what LeRobot
                             decodes (frames as raw uint8 HWC, in index order) plus a JSON index.
dump ROOT DUMP               LeRobotDataset opens ROOT (our export) and DUMP gets the same.
"""
import json
import os
import sys

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("HF_DATASETS_OFFLINE", "1")

import numpy as np  # noqa: E402
import torch  # noqa: E402

torch.set_num_threads(1)
from lerobot.datasets.lerobot_dataset import LeRobotDataset  # noqa: E402

# Frame size; VLA_INTEROP_HW=256x256 makes LIBERO-sized frames for the reader benchmark.
H, W = (int(v) for v in os.environ.get("VLA_INTEROP_HW", "64x96").split("x"))
EPISODES = int(os.environ.get("VLA_INTEROP_EPISODES", "3"))
TASKS = [
    "pick up the black bowl next to the plate and place it on the plate",
    "pick up the ketchup and place it in the basket",
]
CAMS = ["observation.images.image", "observation.images.image2"]


def frame(cam, ep, t):
    """Smooth gradients (video-friendly) that differ along x and y, per camera, episode, step."""
    y = np.arange(H)[:, None]
    x = np.arange(W)[None, :]
    r = (x * 255 // (W - 1) + 0 * y).astype(np.int64)
    g = (y * 255 // (H - 1) + 0 * x).astype(np.int64)
    b = np.full((H, W), (40 * ep + 9 * t + 120 * cam) % 256)
    if cam == 1:
        r, g = g[::-1, :] * 0 + (255 - r), g
    return np.stack([r, g, b], axis=-1).astype(np.uint8)


def length(ep):
    return 6 + 2 * ep


def action(ep, t):
    return np.array([ep * 0.5 + t * 0.01 - j * 0.1 for j in range(7)], dtype=np.float32)


def state(ep, t):
    return np.array([ep - t * 0.02 + j * 0.3 for j in range(8)], dtype=np.float32)


def write(out, kind):
    dtype = "image" if kind == "image" else "video"
    features = {
        CAMS[0]: {"dtype": dtype, "shape": (H, W, 3), "names": ["height", "width", "channel"]},
        CAMS[1]: {"dtype": dtype, "shape": (H, W, 3), "names": ["height", "width", "channel"]},
        "observation.state": {"dtype": "float32", "shape": (8,), "names": None},
        "action": {"dtype": "float32", "shape": (7,), "names": None},
    }
    ds = LeRobotDataset.create(
        repo_id="vla/interop", fps=20, features=features, root=out, robot_type="panda", use_videos=dtype == "video",
        **({"vcodec": "h264"} if kind == "h264" else {}),
    )
    for ep in range(EPISODES):
        for t in range(length(ep)):
            ds.add_frame(
                {
                    CAMS[0]: frame(0, ep, t),
                    CAMS[1]: frame(1, ep, t),
                    "observation.state": state(ep, t),
                    "action": action(ep, t),
                    "task": TASKS[ep % 2],
                }
            )
        ds.save_episode(parallel_encoding=False)
    ds.finalize()


def dump(root, out):
    # torchcodec needs a system FFmpeg, which this machine lacks; PyAV bundles its own.
    ds = LeRobotDataset("vla/interop", root=root, video_backend="pyav")
    items = []
    with open(out + ".frames", "wb") as f:
        for i in range(len(ds)):
            it = ds[i]
            row = {
                "index": int(it["index"]),
                "episode_index": int(it["episode_index"]),
                "frame_index": int(it["frame_index"]),
                "task": it["task"],
                "action": it["action"].tolist(),
                "state": it["observation.state"].tolist(),
            }
            for cam in CAMS:
                if cam in it:
                    img = (it[cam].permute(1, 2, 0).numpy() * 255.0).round().clip(0, 255).astype(np.uint8)
                    row[cam] = list(img.shape)
                    f.write(img.tobytes())
            items.append(row)
    meta = {
        "num_episodes": ds.num_episodes,
        "num_frames": ds.num_frames,
        "fps": ds.fps,
        "codebase_version": ds.meta.info["codebase_version"],
        "video_backend": getattr(ds, "video_backend", None),
        "stats_keys": sorted(ds.meta.stats.keys()) if ds.meta.stats else [],
        "items": items,
    }
    with open(out + ".json", "w") as f:
        json.dump(meta, f)


def main():
    cmd = sys.argv[1]
    if cmd == "write":
        out, dump_to, kind = sys.argv[2], sys.argv[3], sys.argv[4]
        write(out, kind)
        dump(out, dump_to)
    elif cmd == "dump":
        dump(sys.argv[2], sys.argv[3])
    else:
        raise SystemExit(f"unknown command {cmd}")


if __name__ == "__main__":
    main()
