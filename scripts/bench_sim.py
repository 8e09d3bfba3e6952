"""Plain-Python reference loop for scripts/bench_sim.sh: the same task, render settings, reset and
constant action as `vla sim-check`, stepping LIBERO's env directly and producing the same upright
image and proprioception per step. Prints `python: X steps/s`."""
import argparse
import os
import sys
import time

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "crates", "sim", "python"))
import numpy as np  # noqa: E402
import vla_bridge  # noqa: E402  (only to build the env with identical settings)

p = argparse.ArgumentParser()
p.add_argument("--suite", default="libero_spatial")
p.add_argument("--task", default="pick_up_the_black_bowl_next_to_the_plate_and_place_it_on_the_plate")
p.add_argument("--steps", type=int, default=200)
p.add_argument("--image-size", type=int, default=128)
p.add_argument("--fast-render", action="store_true")
a = p.parse_args()

b = vla_bridge.Bridge(a.suite, a.task, a.image_size, False, fast_render=a.fast_render)
b.reset_init(0, 10)
env = b.env
action = np.array([0, 0, 0, 0, 0, 0, -1], dtype=np.float64)
t = time.perf_counter()
for _ in range(a.steps):
    obs, reward, done, info = env.step(action)
    img = np.ascontiguousarray(obs["agentview_image"][::-1, ::-1])
    state = (obs["robot0_eef_pos"], obs["robot0_eef_quat"], obs["robot0_gripper_qpos"], obs["robot0_joint_pos"])
dt = time.perf_counter() - t
print(f"python: {a.steps / dt:.2f} steps/s")
