"""Where one LIBERO control step goes: wraps robosuite's internals with timers and steps the
bridge's own env (`crates/sim/python/vla_bridge.py`) the way `vla eval` / `vla datagen` do.

Prints one table (ms per control step, medians over the measured steps): physics (`sim.step` +
`sim.forward`), the OSC controller (`_pre_action`), the non-camera observables, each camera's
render (`mjv_updateScene` + `mjr_render`) and its pixel read-back (`mjr_readPixels`), the reward /
goal check (`_post_action`), the observation dict (`_get_observations`) and the bridge's
flip-and-pack (`_pack`). Read-only on the simulation: the timers call the wrapped functions
unchanged.

Usage: .venv/bin/python scripts/bench/profile_step.py [--steps 60] [--fast-render] [--no-wrist]
"""
import argparse
import collections
import os
import statistics
import sys
import time

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])
sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "..", "crates", "sim", "python"))
import numpy as np  # noqa: E402
import vla_bridge  # noqa: E402

p = argparse.ArgumentParser()
p.add_argument("--suite", default="libero_spatial")
p.add_argument("--task", default="pick_up_the_black_bowl_next_to_the_plate_and_place_it_on_the_plate")
p.add_argument("--steps", type=int, default=60)
p.add_argument("--image-size", type=int, default=128)
p.add_argument("--fast-render", action="store_true")
p.add_argument("--no-wrist", action="store_true")
a = p.parse_args()

b = vla_bridge.Bridge(a.suite, a.task, a.image_size, not a.no_wrist, fast_render=a.fast_render)
b.reset_init(0, 10)
env = b.env.env  # the robosuite environment
sim = env.sim
acc = collections.defaultdict(float)  # seconds this step, by part
cam_of = {}  # render context call -> camera name


def timed(key, fn):
    def wrapper(*args, **kwargs):
        t = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            acc[key] += time.perf_counter() - t
    return wrapper


ctx = sim._render_context_offscreen
orig_render, orig_read = ctx.render, ctx.read_pixels
names = {sim.model.camera_name2id(c): c for c in env.camera_names}
current = {"cam": "?"}


def render(width, height, camera_id=None, segmentation=False):
    current["cam"] = names.get(camera_id, str(camera_id))
    t = time.perf_counter()
    orig_render(width, height, camera_id=camera_id, segmentation=segmentation)
    acc[f"render {current['cam']}"] += time.perf_counter() - t


def read_pixels(width, height, depth=False, segmentation=False):
    t = time.perf_counter()
    out = orig_read(width, height, depth=depth, segmentation=segmentation)
    acc[f"read-back {current['cam']}"] += time.perf_counter() - t
    return out


ctx.render, ctx.read_pixels = render, read_pixels
sim.step = timed("physics (sim.step)", sim.step)
sim.forward = timed("physics (sim.forward)", sim.forward)
env._pre_action = timed("controller (_pre_action)", env._pre_action)
env._post_action = timed("reward + goal check (_post_action)", env._post_action)
orig_update = env._update_observables
env._update_observables = timed("observables incl. cameras", orig_update)
env._get_observations = timed("observation dict (_get_observations)", env._get_observations)
orig_pack = b._pack
b._pack = timed("bridge flip + pack (_pack)", orig_pack)

action = np.array([0, 0, 0, 0, 0, 0, -1], dtype=np.float64)
rows = collections.defaultdict(list)
totals = []
for i in range(a.steps + 5):
    acc.clear()
    t = time.perf_counter()
    b.step(action)
    total = time.perf_counter() - t
    if i < 5:
        continue  # warm-up
    totals.append(total)
    cams = sum(v for k, v in acc.items() if k.startswith(("render ", "read-back ")))
    acc["observables excl. cameras"] = acc["observables incl. cameras"] - cams
    for k, v in acc.items():
        rows[k].append(v)

med = lambda v: statistics.median(v) * 1e3  # noqa: E731
order = ["physics (sim.step)", "physics (sim.forward)", "controller (_pre_action)", "observables excl. cameras"]
order += sorted(k for k in rows if k.startswith(("render ", "read-back ")))
order += ["reward + goal check (_post_action)", "observation dict (_get_observations)", "bridge flip + pack (_pack)"]
print(f"{a.suite}/{a.task}, {a.image_size} px, {'fast' if a.fast_render else 'default'} render, "
      f"wrist {not a.no_wrist}, {a.steps} steps, load {os.getloadavg()[0]:.2f}")
print(f"{'part':<42} {'ms/step (median)':>16}")
accounted = 0.0
for k in order:
    if k in rows:
        print(f"{k:<42} {med(rows[k]):>16.2f}")
        accounted += med(rows[k])
print(f"{'sum of the parts':<42} {accounted:>16.2f}")
print(f"{'whole Bridge.step':<42} {med(totals):>16.2f}")
