"""Fixed costs of one LIBERO episode and the parts of one drawn frame, per render profile.

The per-step profile (`profile_step.py`) shows that drawing is most of what a rendered step
costs; this script splits what is left: per worker, a `vla sim-worker` process's start up to its
first answer (the embedded interpreter and the LIBERO import), its scene open and its first
resets, timed through the worker protocol with the child's CPU time from /proc; per scene and
episode in this process, the interpreter start and the LIBERO import (each in a fresh child), the
scene's construction (MJCF compile, sim, render context), the reset (LIBERO's hard reset with
`reference_render`, the kept scene's soft reset otherwise, `set_init_state` included) and the 10
settle steps; per drawn frame, `mjv_updateScene`, `mjr_render` and `mjr_readPixels` for
each camera, under each render profile applied to the same scene and state, with each profile's
pixel difference from the first one (max and mean absolute difference, PSNR). Every figure is
wall time and the process's CPU time (all threads, llvmpipe's rasteriser included), since a
loaded machine inflates the first far more than the second.

Profiles (`--profiles`, comma-separated; the first is the reference for the pixel comparison):
  default      the model's own settings, the bridge's default (640x480 offscreen buffer, 4x MSAA,
               reflections, 4096^2 shadow map)
  default-vp   the same with a camera-sized offscreen buffer (same pixels; not measurably faster)
  fast         the bridge's fast render: reflections off, camera-sized buffer, no MSAA
  lean         the bridge's lean render: fast render with every light but the first off
  shadowN      fast render with an N^2 shadow map (e.g. shadow512)
  noshadow     fast render without shadows
  NAME+cull    a profile with the geoms outside the camera's view left out (the bridge's fast and
               lean render do this; the plain names draw every geom)

Usage: .venv/bin/python scripts/bench/profile_render.py [--suite S --task T] [--init 0,1,2]
         [--frames 20] [--profiles default,fast,fast+cull,lean+cull] [--no-fixed] [--vla target/release/vla]
"""
import json
import struct
import argparse
import os
import statistics
import subprocess
import sys
import time

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])
HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "..", "crates", "sim", "python"))
import numpy as np  # noqa: E402

T1 = ("libero_spatial", "pick_up_the_black_bowl_next_to_the_plate_and_place_it_on_the_plate")


class Clock:
    """Wall and process-CPU milliseconds of a block."""

    def __enter__(self):
        self.w, self.c = time.perf_counter(), time.process_time()
        return self

    def __exit__(self, *exc):
        self.wall = (time.perf_counter() - self.w) * 1e3
        self.cpu = (time.process_time() - self.c) * 1e3


def child_ms(code):
    """Wall time of a fresh interpreter running `code`, and the CPU time it reports for it."""
    t = time.perf_counter()
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    return (time.perf_counter() - t) * 1e3, float(out.strip().splitlines()[-1] or 0.0)


def child_cpu_ms(pid):
    """utime + stime of a child process so far, from /proc (clock ticks)."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) * 1e3 / os.sysconf("SC_CLK_TCK")


def worker_costs(vla, suite, task, init, row):
    """A `vla sim-worker`'s own fixed costs, through its protocol (`crates/sim/src/worker/protocol.rs`)."""
    for label, opts in (("default", {}), ("fast", {"fast_render": True})):
        child = subprocess.Popen([vla, "sim-worker"], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                 stderr=subprocess.DEVNULL)

        def ask(req):
            head = json.dumps(req).encode()
            child.stdin.write(struct.pack("<I", len(head)) + head + struct.pack("<I", 0))
            child.stdin.flush()
            n = struct.unpack("<I", child.stdout.read(4))[0]
            reply = json.loads(child.stdout.read(n))
            n = struct.unpack("<I", child.stdout.read(4))[0]
            child.stdout.read(n)  # the raw part: an observation's pixels
            if "Error" in reply:
                raise SystemExit(f"vla sim-worker: {reply['Error']['message']}")

        env = {"image_size": 128, "wrist": True, "fast_render": False, "settle_steps": 10, "bddl_override": None}
        env.update(opts)
        steps = [("process start + LIBERO import (first answer: a BDDL read)", {"TaskBddl": {"suite": suite, "task": task}}),
                 ("scene open", {"Open": {"suite": suite, "task": task, "opts": env}})]
        steps += [(f"reset {k + 1} (init {i}, 10 settle steps, last drawn)", {"Reset": [{"Init": i}, "Render"]})
                  for k, i in enumerate(init[k % len(init)] for k in range(2))]
        t, c = time.perf_counter(), 0.0
        for what, req in steps:
            ask(req)
            now, cpu = time.perf_counter(), child_cpu_ms(child.pid)
            row(f"worker, {label}: {what}", (now - t) * 1e3, cpu - c)
            t, c = now, cpu
        child.stdin.close()
        child.wait()


def fixed_costs(suite, task, init, row):
    """The per-episode and per-scene costs, in the order a worker pays them."""
    import vla_bridge

    wall, cpu = child_ms("import time; print(time.process_time() * 1e3)")
    row("interpreter start (python -c, child)", wall, cpu)
    code = ("import os, time; os.environ.setdefault('MUJOCO_GL', 'egl'); t = time.process_time(); "
            "from libero.libero.envs import OffScreenRenderEnv; from libero.libero import benchmark; "
            "print((time.process_time() - t) * 1e3)")
    wall, cpu = child_ms(code)
    row("LIBERO import (child, incl. its interpreter start)", wall, cpu)
    import robosuite.environments.base as base
    from robosuite.utils.binding_utils import MjSim

    parts = {}

    def timed(key, fn):
        def wrapper(*args, **kwargs):
            with Clock() as c:
                out = fn(*args, **kwargs)
            w, u = parts.get(key, (0.0, 0.0))
            parts[key] = (w + c.wall, u + c.cpu)
            return out
        return wrapper

    compile_, context = MjSim.__dict__["from_xml_string"], base.MjRenderContextOffscreen
    MjSim.from_xml_string = staticmethod(timed("MJCF compile (MjSim.from_xml_string)", MjSim.from_xml_string))
    base.MjRenderContextOffscreen = timed("render context (EGL + mjr_makeContext)", context)
    for mode, kw in (("libero (hard reset)", {"reference_render": True}), ("default", {}), ("fast", {"fast_render": True})):
        parts.clear()
        with Clock() as c:
            b = vla_bridge.Bridge(suite, task, 128, True, **kw)
        row(f"{mode}: scene construction", c.wall, c.cpu)
        for k, (w, u) in parts.items():
            row(f"  of which {k}", w, u)
        for k in range(2):
            state = b._init_states[init[k % len(init)]]
            with Clock() as c:
                b.reset_state(state, 0, render=False)
            kind = "soft" if b.keep_scene else "hard"
            row(f"{mode}: reset {k + 1} ({kind}, incl. set_init_state)", c.wall, c.cpu)
            with Clock() as c:
                b._settle(10, True)
            row(f"{mode}: 10 settle steps (last one drawn)", c.wall, c.cpu)
        b.close()
    MjSim.from_xml_string, base.MjRenderContextOffscreen = compile_, context


# name -> (camera-sized buffer, MSAA samples or None for the model's, reflections, shadow size or
# None for the model's, shadows, only the first light)
def profile_settings(name):
    name = name.removesuffix("+cull")
    if name == "default":
        return (False, None, True, None, True, False)
    if name == "default-vp":
        return (True, None, True, None, True, False)
    if name == "fast":
        return (True, 0, False, None, True, False)
    if name == "lean":
        return (True, 0, False, None, True, True)
    if name.startswith("shadow") and name[6:].isdigit():
        return (True, 0, False, int(name[6:]), True, False)
    if name == "noshadow":
        return (True, 0, False, None, False, False)
    raise SystemExit(f"unknown profile {name!r}")


def apply(b, name, base):
    """Reconfigures the scene's render context for a profile (from the model's own settings)."""
    import mujoco

    vp, samples, refl, shadow, shadows, one_light = profile_settings(name)
    sim = b.env.env.sim
    ctx, m = sim._render_context_offscreen, sim.model
    b._activate()
    m.vis.global_.offwidth, m.vis.global_.offheight = (b.image_size, b.image_size) if vp else base[:2]
    m.vis.quality.offsamples = base[2] if samples is None else samples
    m.vis.quality.shadowsize = base[3] if shadow is None else shadow
    m._model.light_active[:] = base[4]
    if one_light:
        m._model.light_active[1:] = 0
    ctx.con.free()
    ctx._set_mujoco_context_and_buffers()
    ctx.scn.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = int(refl)
    ctx.scn.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = int(shadows)
    ctx.__dict__.pop("render", None)  # robosuite's own render method again
    if name.endswith("+cull"):
        b._cull_outside_view(ctx)


def draw(b, cam, size, parts):
    """One frame the way robosuite's camera sensor draws it (`MjRenderContext.render`, i.e.
    `mjv_updateScene` + `mjr_render`, then `read_pixels`), timed by part."""
    import mujoco

    sim = b.env.env.sim
    ctx = sim._render_context_offscreen
    rect = mujoco.MjrRect(0, 0, size, size)
    rgb = np.empty((size, size, 3), dtype=np.uint8)
    with Clock() as c:
        ctx.render(size, size, camera_id=sim.model.camera_name2id(cam))
    parts["scene + render"].append((c.wall, c.cpu))
    with Clock() as c:
        mujoco.mjr_readPixels(rgb, None, rect, ctx.con)
    parts["read-back"].append((c.wall, c.cpu))
    return rgb


def diff(a, b):
    d = np.abs(a.astype(np.int16) - b.astype(np.int16))
    mse = float(np.mean(d.astype(np.float64) ** 2))
    psnr = float("inf") if mse == 0 else 10 * np.log10(255.0 ** 2 / mse)
    return int(d.max()), float(d.mean()), psnr, int(np.count_nonzero(d.any(axis=-1)))


def frames(suite, task, init, profiles, n, row):
    import vla_bridge

    b = vla_bridge.Bridge(suite, task, 128, True, reference_render=True)
    m = b.env.env.sim.model
    base = (m.vis.global_.offwidth, m.vis.global_.offheight, m.vis.quality.offsamples, m.vis.quality.shadowsize,
            m._model.light_active.copy())
    print(f"model's render settings: offscreen {base[0]}x{base[1]}, {base[2]}x MSAA, shadow map {base[3]}^2, "
          f"{m._model.nlight} lights (cast shadows: {list(m._model.light_castshadow)})")
    ref = {}
    for i in init:
        b.reset_init(i, 10, render=False)
        for name in profiles:
            apply(b, name, base)
            for cam in ("agentview", "robot0_eye_in_hand"):
                parts = {"scene + render": [], "read-back": []}
                img = draw(b, cam, 128, {k: [] for k in parts})  # warm-up (texture upload, buffers)
                for _ in range(n):
                    img2 = draw(b, cam, 128, parts)
                    if not np.array_equal(img, img2):
                        raise SystemExit(f"{name} {cam}: the same state drew two different frames")
                med = {k: (statistics.median(x for x, _ in v), statistics.median(y for _, y in v)) for k, v in parts.items()}
                whole = tuple(sum(med[k][j] for k in med) for j in (0, 1))
                key = (i, cam)
                ref.setdefault(key, img)
                mx, mean, psnr, npx = diff(ref[key], img)
                print(f"  init {i:2d} {name:<10} {cam:<18} " + "  ".join(f"{k} {w:6.2f}/{c:6.2f}" for k, (w, c) in med.items())
                      + f"  frame {whole[0]:6.2f}/{whole[1]:6.2f}  vs {profiles[0]}: max {mx:3d} mean {mean:6.3f}"
                      + f" PSNR {psnr:5.1f} dB, {npx} px differ")
                row((name, cam), whole[0], whole[1], extra=(mx, mean, psnr, npx))
        apply(b, "default", base)
    b.close()


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--suite", default=T1[0])
    p.add_argument("--task", default=T1[1])
    p.add_argument("--init", default="0,1,2", help="official init states (comma-separated)")
    p.add_argument("--frames", type=int, default=20, help="timed draws per camera, profile and state")
    p.add_argument("--profiles", default="default,fast,fast+cull,lean+cull")
    p.add_argument("--no-fixed", action="store_true", help="skip the per-episode fixed costs")
    p.add_argument("--vla", default=os.path.join(HERE, "..", "..", "target", "release", "vla"),
                   help="the vla binary whose sim-worker is timed (skipped when missing)")
    a = p.parse_args()
    init = [int(v) for v in a.init.split(",")]
    profiles = a.profiles.split(",")
    print(f"{a.suite}/{a.task}, 128 px, agentview + wrist, load {os.getloadavg()[0]:.2f}; ms wall / ms CPU")
    if not a.no_fixed:
        print("per worker, per scene and per episode:")
        if os.path.exists(a.vla):
            worker_costs(a.vla, a.suite, a.task, init, lambda k, w, c: print(f"  {k:<62} {w:8.1f} / {c:8.1f}", flush=True))
        fixed_costs(a.suite, a.task, init, lambda k, w, c: print(f"  {k:<62} {w:8.1f} / {c:8.1f}"))
    print("per drawn frame (medians; mjv_updateScene + mjr_render, mjr_readPixels):")
    acc = {}

    def keep(k, w, c, extra):
        acc.setdefault(k, []).append((w, c) + extra)

    frames(a.suite, a.task, init, profiles, a.frames, keep)
    print(f"summary over init states {a.init} (means of the per-state medians; pixels vs {profiles[0]}):")
    for (name, cam), v in acc.items():
        col = list(zip(*v))
        fin = [x for x in col[4] if np.isfinite(x)]
        psnr = f"{min(fin):5.1f}" if fin else "  inf"
        print(f"  {name:<10} {cam:<18} {np.mean(col[0]):7.2f} wall / {np.mean(col[1]):7.2f} CPU ms per frame;"
              f" max diff {max(col[2]):3d}, mean abs {np.mean(col[3]):6.3f}, PSNR (worst) {psnr} dB, px differ {max(col[5])}")


if __name__ == "__main__":
    main()
