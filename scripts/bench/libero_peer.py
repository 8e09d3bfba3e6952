"""The plain-Python LIBERO evaluation loop that scripts/bench_eval.sh compares `vla eval` with,
written the way OpenVLA's `run_libero_eval.py` (and LeRobot's LIBERO env) write it:
`OffScreenRenderEnv(bddl_file_name, camera_heights, camera_widths)` with LIBERO's default cameras
(agentview + robot0_eye_in_hand), `env.reset()`, `env.set_init_state(init)`, 10 settle no-op
steps `[0, 0, 0, 0, 0, 0, -1]`, then one `env.step` per action, reading both images (flipped
upright) and the 8-D proprio state every step, stopping at `done` or the step limit. The policy is
the zero action (so the peer pays nothing for a model).

`--same-render` applies the bridge's fast render (no hard reset, reflections off, a render-size
offscreen buffer without multisampling), so the peer draws the very pixels `vla eval
--fast-render` draws. Prints `peer: <steps> policy steps, <episodes> episodes, <s> s`.

Usage: .venv/bin/python scripts/bench/libero_peer.py --suite S --task T --inits 3,7 --max-steps 120
"""
import argparse
import os
import sys
import time

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])
import numpy as np  # noqa: E402

t_start = time.perf_counter()
p = argparse.ArgumentParser()
p.add_argument("--suite", default="libero_spatial")
p.add_argument("--task", default="pick_up_the_black_bowl_next_to_the_plate_and_place_it_on_the_plate")
p.add_argument("--inits", required=True, help="comma-separated official init-state indices")
p.add_argument("--max-steps", type=int, default=120)
p.add_argument("--resolution", type=int, default=128)
p.add_argument("--same-render", action="store_true")
a = p.parse_args()

from libero.libero import benchmark, get_libero_path  # noqa: E402
from libero.libero.envs import OffScreenRenderEnv  # noqa: E402


def quat2axisangle(quat):
    """As run_libero_eval.py's robot_utils (robosuite's convention)."""
    quat = quat.copy()
    quat[3] = min(max(quat[3], -1.0), 1.0)
    den = np.sqrt(1.0 - quat[3] * quat[3])
    if np.isclose(den, 0.0):
        return np.zeros(3)
    return (quat[:3] * 2.0 * np.arccos(quat[3])) / den


bench = benchmark.get_benchmark_dict()[a.suite]()
names = [t.name for t in bench.tasks]
task_id = names.index(a.task)
task = bench.get_task(task_id)
init_states = bench.get_task_init_states(task_id)
bddl = os.path.join(get_libero_path("bddl_files"), task.problem_folder, task.bddl_file)
kwargs = {"bddl_file_name": bddl, "camera_heights": a.resolution, "camera_widths": a.resolution}
if a.same_render:
    kwargs["hard_reset"] = False
env = OffScreenRenderEnv(**kwargs)
env.seed(0)


def same_render():
    """The bridge's fast render (crates/sim/python/vla_bridge.py `_configure_render`)."""
    import mujoco

    sim = env.env.sim
    ctx = sim._render_context_offscreen
    ctx.gl_ctx.make_current()
    m = sim.model
    m.vis.global_.offwidth = a.resolution
    m.vis.global_.offheight = a.resolution
    m.vis.quality.offsamples = 0
    ctx.con.free()
    ctx._set_mujoco_context_and_buffers()
    ctx.scn.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0


dummy = [0, 0, 0, 0, 0, 0, -1]
steps = successes = 0
configured = False
inits = [int(i) for i in a.inits.split(",") if i]
for i in inits:
    env.reset()
    if a.same_render and not configured:
        same_render()
        configured = True
    obs = env.set_init_state(init_states[i])
    t = 0
    while t < a.max_steps + 10:
        if t < 10:
            obs, reward, done, info = env.step(dummy)
            t += 1
            continue
        img = np.ascontiguousarray(obs["agentview_image"][::-1, ::-1])
        wrist = np.ascontiguousarray(obs["robot0_eye_in_hand_image"][::-1, ::-1])
        state = np.concatenate((obs["robot0_eef_pos"], quat2axisangle(obs["robot0_eef_quat"]), obs["robot0_gripper_qpos"]))
        assert img.shape == wrist.shape == (a.resolution, a.resolution, 3) and state.shape == (8,)
        obs, reward, done, info = env.step(dummy)
        steps += 1
        t += 1
        if done:
            successes += 1
            break
env.close()
print(f"peer: {steps} policy steps, {len(inits)} episodes, {successes} successes, {time.perf_counter() - t_start:.2f} s")
