"""Rendered LIBERO frames as LeRobot video datasets, for the reader benchmark
(scripts/bench_lerobot.sh): the decoder's cost depends on what the frames hold, and the
interop tests' synthetic gradients compress (and decode) far more easily than a rendered scene.

frames HDF5 OUT.npz     (project venv, h5py) every demo's agentview and wrist frames of a
                        `vla datagen` file, as uint8 HWC arrays per demo
write OUT.npz ROOT KIND (LeRobot venv) LeRobot's own writer turns them into a v3.0 dataset at
                        ROOT: KIND `av1` (its default codec) or `h264`, 20 fps, with the
                        demos' states and actions
"""
import os
import sys

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("HF_DATASETS_OFFLINE", "1")

import numpy as np  # noqa: E402

CAMS = {"agentview_rgb": "observation.images.image", "eye_in_hand_rgb": "observation.images.image2"}


def frames(hdf5, out):
    import h5py

    arrays = {}
    with h5py.File(hdf5, "r") as f:
        for name in sorted(f["data"].keys()):
            demo = f["data"][name]
            for key in CAMS:
                arrays[f"{name}/{key}"] = np.asarray(demo["obs"][key], dtype=np.uint8)
            arrays[f"{name}/actions"] = np.asarray(demo["actions"], dtype=np.float32)
            state = np.concatenate([demo["obs"]["ee_states"][:], demo["obs"]["gripper_states"][:]], axis=1)
            arrays[f"{name}/state"] = state.astype(np.float32)[:, :8]
    np.savez(out, **arrays)
    print(f"{len([k for k in arrays if k.endswith('/actions')])} demos from {hdf5} -> {out}")


def write(src, root, kind):
    import torch
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    torch.set_num_threads(1)
    z = np.load(src)
    demos = sorted({k.split("/")[0] for k in z.files})
    h, w, _ = z[f"{demos[0]}/agentview_rgb"].shape[1:]
    features = {cam: {"dtype": "video", "shape": (h, w, 3), "names": ["height", "width", "channel"]} for cam in CAMS.values()}
    features["observation.state"] = {"dtype": "float32", "shape": (8,), "names": None}
    features["action"] = {"dtype": "float32", "shape": (7,), "names": None}
    ds = LeRobotDataset.create(repo_id="vla/bench", fps=20, features=features, root=root, robot_type="panda",
                               use_videos=True, **({"vcodec": "h264"} if kind == "h264" else {}))
    for d in demos:
        for t in range(z[f"{d}/actions"].shape[0]):
            item = {cam: z[f"{d}/{key}"][t] for key, cam in CAMS.items()}
            item.update({"observation.state": z[f"{d}/state"][t], "action": z[f"{d}/actions"][t], "task": "bench"})
            ds.add_frame(item)
        ds.save_episode(parallel_encoding=False)
    ds.finalize()
    print(f"{len(demos)} episodes, {h}x{w}, {kind} -> {root}")


if __name__ == "__main__":
    if len(sys.argv) == 4 and sys.argv[1] == "frames":
        frames(sys.argv[2], sys.argv[3])
    elif len(sys.argv) == 5 and sys.argv[1] == "write" and sys.argv[4] in ("av1", "h264"):
        write(sys.argv[2], sys.argv[3], sys.argv[4])
    else:
        raise SystemExit(__doc__)
