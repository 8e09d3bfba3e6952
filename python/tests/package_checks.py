"""The `vla_lt` wheel's API: policy metadata, predict / act shapes and chunk execution, Python
exceptions with the Rust message, the task registry and LIBERO HDF5 demos into numpy (checked
against what the Rust reader returned). Prints `all checks passed`."""
import argparse
import json

import numpy as np
import vla_lt


def raises(exc, needle, f, *args):
    try:
        f(*args)
    except exc as e:
        assert needle in str(e), f"expected {needle!r} in {e!r}"
        return str(e)
    raise AssertionError(f"{f.__name__}{args!r} raised nothing")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--policy", required=True)
    ap.add_argument("--demo-file", required=True)
    ap.add_argument("--expect", required=True)
    a = ap.parse_args()

    p = vla_lt.Policy.load(a.policy)
    m = p.metadata
    assert (p.chunk, p.action_horizon, m["render_size"], m["fast_render"], m["use_wrist"]) == (8, 8, 128, True, True), m
    print(f"{p!r}: {m}")
    rng = np.random.default_rng(0)
    obs = {
        "agentview_image": rng.integers(0, 256, (128, 128, 3), dtype=np.uint8),
        "robot0_eye_in_hand_image": rng.integers(0, 256, (128, 128, 3), dtype=np.uint8),
        "robot0_eef_pos": np.array([-0.2, 0.0, 1.1]),
        "robot0_eef_quat": np.array([1.0, 0.0, 0.0, 0.0]),
        "robot0_gripper_qpos": np.array([0.04, -0.04]),
    }
    instr = "put the bowl on top of the cabinet"
    chunk = p.predict(obs, instr)
    assert chunk.shape == (8, 7) and chunk.dtype == np.float32 and set(np.abs(chunk[:, 6])) == {1.0}, chunk
    p.reset()
    acts = [p.act(obs, instr) for _ in range(9)]
    assert np.array_equal(np.stack(acts[:8]), chunk) and p.queries == 2, p.queries
    up = dict(obs, agentview_image=obs["agentview_image"][::-1, ::-1], robot0_eye_in_hand_image=obs["robot0_eye_in_hand_image"][::-1, ::-1])
    assert np.array_equal(vla_lt.Policy.load(a.policy, images="upright").predict(up, instr), chunk)
    print("predict (8, 7) float32; act executes the chunk then queries again; images='upright' = raw flipped")

    bad = dict(obs, agentview_image=np.zeros((128, 64, 3), np.uint8))
    print("wrong shape ->", raises(vla_lt.ObservationError, "agentview_image has shape", p.predict, bad, instr))
    bad = {k: v for k, v in obs.items() if k != "robot0_gripper_qpos"}
    print("missing key ->", raises(vla_lt.ObservationError, "missing key robot0_gripper_qpos", p.predict, bad, instr))
    bad = dict(obs, robot0_eef_quat=np.array([0.0, 0.0, np.inf, 1.0]))
    print("non-finite ->", raises(vla_lt.ObservationError, "robot0_eef_quat[2] is inf", p.predict, bad, instr))
    assert issubclass(vla_lt.ObservationError, vla_lt.VlaError)
    print("no policy ->", raises(vla_lt.VlaError, "/nonexistent/policy", vla_lt.Policy.load, "/nonexistent/policy"))

    core = vla_lt.tasks("core")
    assert len(core) == 10 and core[0]["full"] == 46 and core[0]["lt"] == 46 and core[9]["lt"] == 5, core[9]
    assert [t["core_index"] for t in vla_lt.tasks("core:1,8")] == [1, 8]
    assert len(vla_lt.tasks("pretrain")) == 20
    print("unknown task set ->", raises(vla_lt.VlaError, "nope", vla_lt.tasks, "nope"))
    print(f"tasks: core {len(core)} (T1 full {core[0]['full']}, T10 lt {core[9]['lt']}), pretrain 20")

    want = json.load(open(a.expect))
    info = vla_lt.demo_info(a.demo_file)
    assert info["demos"] == want["demos"], info
    d = vla_lt.read_demo(a.demo_file, 1)
    assert np.allclose(d["actions"], np.array(want["actions"])) and d["actions"].dtype == np.float64
    assert int(d["agentview_rgb"][0].astype(np.uint64).sum()) == want["frame0_sum"]
    assert list(d["agentview_rgb"][0, 0, 0]) == want["frame0_first_pixel"]
    assert np.allclose(d["ee_states"], np.array(want["ee_states"]))
    raw = vla_lt.read_demo(a.demo_file, want["demos"][1], upright=False)
    assert np.array_equal(raw["agentview_rgb"], d["agentview_rgb"][:, ::-1, ::-1])
    assert d["eye_in_hand_rgb"].shape == d["agentview_rgb"].shape
    print("bad demo index ->", raises(vla_lt.VlaError, "out of range", vla_lt.read_demo, a.demo_file, 7))
    print("missing file ->", raises(vla_lt.VlaError, "/nonexistent.hdf5", vla_lt.read_demo, "/nonexistent.hdf5"))
    print(f"demo {d['name']}: actions {d['actions'].shape}, agentview {d['agentview_rgb'].shape} upright, as the Rust reader")
    print("all checks passed")


if __name__ == "__main__":
    main()
