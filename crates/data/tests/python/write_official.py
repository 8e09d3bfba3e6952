"""Writes a tiny file in LIBERO's official layout with h5py, as scripts/create_dataset.py does
(opengl convention: frames stored upside down, i.e. the upright frame rotated by 180 degrees;
contiguous unchunked image datasets; f64 floats; u8 rewards/dones; str attributes).

usage: write_official.py OUT.hdf5 official|lenient
"lenient" stores what other tools write: f32 floats, int64 rewards, bool dones, fixed-length
byte-string attributes, an int32 num_demos, no eye_in_hand camera, gzip frames in h5py's
automatic (multi-frame) chunks as robomimic writes them, and a 512-byte user block.
"""
import json
import sys

import h5py
import numpy as np

from format_formulas import INSTRUCTION, actions, prop, states, upright_frames

N_DEMOS, H, W = 11, 8, 6


def main(out, variant):
    lenient = variant == "lenient"
    fdt = np.float32 if lenient else np.float64

    def text(s):
        return np.bytes_(s.encode()) if lenient else s

    total = 0
    with h5py.File(out, "w", userblock_size=512 if lenient else 0) as f:
        grp = f.create_group("data")
        grp.attrs["env_name"] = text("Libero_Tabletop_Manipulation")
        grp.attrs["problem_info"] = json.dumps(
            {"problem_name": "libero_tabletop_manipulation", "domain_name": "robosuite",
             "language_instruction": INSTRUCTION})
        grp.attrs["macros_image_convention"] = "opengl"
        grp.attrs["bddl_file_name"] = "libero/bddl_files/libero_spatial/task.bddl"
        grp.attrs["bddl_file_content"] = text("(define (problem LIBERO_Tabletop_Manipulation))")
        grp.attrs["env_args"] = json.dumps({"type": 1, "env_name": "Libero_Tabletop_Manipulation",
                                            "env_kwargs": {"camera_heights": H}})
        for d in range(N_DEMOS):
            t = 3 + d
            ep = grp.create_group(f"demo_{d}")
            obs = ep.create_group("obs")
            ee = prop(d, t, 6, 6.0)
            obs.create_dataset("gripper_states", data=prop(d, t, 2, 2.0).astype(fdt))
            obs.create_dataset("joint_states", data=prop(d, t, 7, 7.0).astype(fdt))
            obs.create_dataset("ee_states", data=ee.astype(fdt))
            obs.create_dataset("ee_pos", data=ee[:, :3].astype(fdt))
            obs.create_dataset("ee_ori", data=ee[:, 3:].astype(fdt))
            frames = np.ascontiguousarray(upright_frames(d, t, H, W)[:, ::-1, ::-1])
            if lenient:
                obs.create_dataset("agentview_rgb", data=frames, compression="gzip")
            else:
                obs.create_dataset("agentview_rgb", data=frames)
            if not lenient:
                wr = upright_frames(d, t, H, W, wrist=True)
                obs.create_dataset("eye_in_hand_rgb", data=np.ascontiguousarray(wr[:, ::-1, ::-1]))
            st = states(d, t)
            ep.create_dataset("actions", data=actions(d, t).astype(fdt))
            ep.create_dataset("states", data=st.astype(fdt))
            ep.create_dataset("robot_states", data=prop(d, t, 9, 9.0).astype(fdt))
            flags = np.zeros(t, dtype=np.uint8)
            flags[-1] = 1
            ep.create_dataset("rewards", data=flags.astype(np.int64) if lenient else flags)
            ep.create_dataset("dones", data=flags.astype(bool) if lenient else flags)
            ep.attrs["num_samples"] = t
            ep.attrs["model_file"] = text(f'<mujoco model="demo{d}"/>')
            ep.attrs["init_state"] = st[0]
            total += t
        grp.attrs["num_demos"] = np.int32(N_DEMOS) if lenient else N_DEMOS
        grp.attrs["total"] = total
    print(f"wrote {out}: {N_DEMOS} demos, {total} frames")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
