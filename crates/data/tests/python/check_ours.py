"""Reads a file written by the Rust DatasetWriter with h5py and checks attributes, shapes,
dtypes, chunking/compression and values against format_formulas.py. Exits non-zero on the
first mismatch; prints "ok" otherwise.

usage: check_ours.py FILE N_DEMOS T_BASE H W WRIST(0|1) CONVENTION(opengl|opencv)
demo d has T_BASE + d steps.
"""
import json
import sys

import h5py
import numpy as np

from format_formulas import INSTRUCTION, STATE_DIM, actions, prop, states, upright_frames


def expect(cond, what):
    if not cond:
        print(f"MISMATCH: {what}")
        sys.exit(1)


def check_dataset(ds, name, shape, dtype, values=None):
    expect(ds.shape == shape, f"{name} shape {ds.shape} != {shape}")
    expect(ds.dtype == dtype, f"{name} dtype {ds.dtype} != {dtype}")
    if values is not None:
        expect(np.array_equal(ds[()], values), f"{name} values differ")


def main(path, n, t_base, h, w, wrist, conv):
    with h5py.File(path, "r") as f:
        data = f["data"]
        a = data.attrs
        for k in ["env_name", "problem_info", "bddl_file_name", "bddl_file_content", "env_args",
                  "macros_image_convention"]:
            expect(isinstance(a[k], str), f"data.attrs[{k}] is {type(a[k])}, not str")
        pi = json.loads(a["problem_info"])
        expect(pi["language_instruction"] == INSTRUCTION, f"language_instruction {pi}")
        expect(json.loads(a["env_args"])["type"] == 1, "env_args")
        expect(a["macros_image_convention"] == conv, f"convention {a['macros_image_convention']}")
        expect(int(a["num_demos"]) == n, f"num_demos {a['num_demos']}")
        expect(a["num_demos"].dtype == np.int64, f"num_demos dtype {a['num_demos'].dtype}")
        expect(int(a["total"]) == sum(t_base + d for d in range(n)), f"total {a['total']}")
        expect(sorted(data.keys()) == sorted(f"demo_{d}" for d in range(n)), f"keys {list(data.keys())}")
        for d in range(n):
            t = t_base + d
            ep = data[f"demo_{d}"]
            check_dataset(ep["actions"], "actions", (t, 7), np.float64, actions(d, t))
            check_dataset(ep["states"], "states", (t, STATE_DIM), np.float64, states(d, t))
            check_dataset(ep["robot_states"], "robot_states", (t, 9), np.float64, prop(d, t, 9, 9.0))
            flags = np.zeros(t, dtype=np.uint8)
            flags[-1] = 1
            check_dataset(ep["rewards"], "rewards", (t,), np.uint8, flags)
            check_dataset(ep["dones"], "dones", (t,), np.uint8, flags)
            obs = ep["obs"]
            ee = prop(d, t, 6, 6.0)
            check_dataset(obs["gripper_states"], "gripper_states", (t, 2), np.float64, prop(d, t, 2, 2.0))
            check_dataset(obs["joint_states"], "joint_states", (t, 7), np.float64, prop(d, t, 7, 7.0))
            check_dataset(obs["ee_states"], "ee_states", (t, 6), np.float64, ee)
            check_dataset(obs["ee_pos"], "ee_pos", (t, 3), np.float64, ee[:, :3])
            check_dataset(obs["ee_ori"], "ee_ori", (t, 3), np.float64, ee[:, 3:])
            cams = [("agentview_rgb", False)] + ([("eye_in_hand_rgb", True)] if wrist else [])
            for cam, is_wrist in cams:
                up = upright_frames(d, t, h, w, wrist=is_wrist)
                stored = up if conv == "opencv" else np.ascontiguousarray(up[:, ::-1, ::-1])
                check_dataset(obs[cam], cam, (t, h, w, 3), np.uint8, stored)
                expect(obs[cam].chunks == (1, h, w, 3), f"{cam} chunks {obs[cam].chunks}")
                expect(obs[cam].compression == "gzip", f"{cam} compression {obs[cam].compression}")
            expect(wrist or "eye_in_hand_rgb" not in obs, "unexpected eye_in_hand_rgb")
            e = ep.attrs
            expect(int(e["num_samples"]) == t, f"num_samples {e['num_samples']}")
            expect(np.array_equal(e["init_state"], states(d, t)[0]), "init_state")
            expect(e["init_state"].dtype == np.float64, "init_state dtype")
            expect(e["model_file"] == f'<mujoco model="demo{d}"/>', f"model_file {e['model_file']}")
            expect(int(e["source_seed"]) == 1000 + d, f"source_seed {e['source_seed']}")
            expect(bool(e["flag_matches_official_init"]) == (d % 2 == 0), "flag_matches_official_init")
            expect(isinstance(e["flag_matches_official_init"], (bool, np.bool_)),
                   f"flag type {type(e['flag_matches_official_init'])}")
            expect(e["note"] == f"demo {d}", f"note {e['note']}")
            expect(float(e["score"]) == 0.5 + d, f"score {e['score']}")
    print("ok")


if __name__ == "__main__":
    p, n, tb, h, w, wr, conv = sys.argv[1:8]
    main(p, int(n), int(tb), int(h), int(w), wr == "1", conv)
