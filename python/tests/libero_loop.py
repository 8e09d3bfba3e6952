"""LIBERO's own evaluation loop in Python, driving a vla-lt policy from outside Rust.

It builds LIBERO's `OffScreenRenderEnv` for a task, resets it to official init states, runs
LIBERO's 10 settle no-op steps and then the policy until `done` or the step limit, and prints
one JSON line per episode (task, init, success, steps, queries, every executed action).

The policy is either the installed wheel (`--via wheel`: `vla_lt.Policy.act`) or a `vla serve`
server through openpi's client (`--via server`: `openpi_client.WebsocketClientPolicy` with its
`ActionChunkBroker` executing the checkpoint's horizon). The proof tests compare these lines
with `vla eval`'s actions on the same init states (crates/train/tests/python_policy.rs).

The environment is configured as `vla eval` configures it for the checkpoint (its recorded
render mode and size), with the protocol that makes a reset a function of the init state
alone; each step below is LIBERO / robosuite API, and each says why it is needed:
- numpy's global RNG seeded from the init state's bytes before `reset()`: LIBERO re-places the
  fixtures (cabinet, stove, rack; bodies outside the flattened state) from it, and
  `set_init_state` does not restore them;
- fast render (`--fast-render`): `hard_reset=False`, then a 128x128 offscreen buffer without
  multisampling and reflections off; before each soft reset the fixtures' root bodies go back to
  their XML poses (LIBERO samples region placements from the poses the previous reset left),
  and the gripper's accumulated command is zeroed (a hard reset rebuilds it as zeros).
"""
import argparse
import json
import os
import sys
import zlib

import numpy as np

SETTLE = np.array([0, 0, 0, 0, 0, 0, -1], dtype=np.float64)


def fixture_xml_poses(env):
    e = env.env
    live = e.sim.model._model
    poses = []
    for fixture in e.fixtures_dict.values():
        el = e.model.worldbody.find(f".//body[@name='{fixture.root_body}']")
        pos = np.array([float(v) for v in el.get("pos", "0 0 0").split()])
        quat = np.array([float(v) for v in el.get("quat", "1 0 0 0").split()])
        poses.append((live.body(fixture.root_body).id, pos, quat))
    return poses


def fast_render(env, size, done=[]):
    """Once per render context (a soft reset keeps it)."""
    import mujoco

    sim = env.env.sim
    ctx = sim._render_context_offscreen
    if any(c is ctx for c in done):
        return
    done.append(ctx)
    sim.model.vis.global_.offwidth = size
    sim.model.vis.global_.offheight = size
    sim.model.vis.quality.offsamples = 0
    ctx.con.free()
    ctx._set_mujoco_context_and_buffers()
    ctx.scn.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0


def reset(env, state, fast, size, fixtures):
    np.random.seed(zlib.crc32(np.ascontiguousarray(state, dtype=np.float64).tobytes()))
    if fast:
        live = env.env.sim.model._model
        for body, pos, quat in fixtures:
            live.body_pos[body], live.body_quat[body] = pos, quat
    env.reset()
    if fast:
        fast_render(env, size)
        for robot in env.env.robots:
            robot.gripper.current_action = np.zeros_like(robot.gripper.current_action)
    obs = env.set_init_state(state)
    for _ in range(10):
        obs, _, _, _ = env.step(SETTLE)
    return obs


class WheelPolicy:
    def __init__(self, path):
        import vla_lt

        self.p = vla_lt.Policy.load(path)

    def reset(self):
        self.p.reset()

    def act(self, obs, instruction):
        return self.p.act(obs, instruction)

    def queries(self):
        return self.p.queries


class ServerPolicy:
    """openpi's client: the request is the env's observation plus `prompt`."""

    KEYS = ("agentview_image", "robot0_eye_in_hand_image", "robot0_eef_pos", "robot0_eef_quat", "robot0_gripper_qpos")

    def __init__(self, port):
        from openpi_client import action_chunk_broker, websocket_client_policy

        self.client = websocket_client_policy.WebsocketClientPolicy(host="127.0.0.1", port=port)
        meta = self.client.get_server_metadata()
        self.broker = action_chunk_broker.ActionChunkBroker(self.client, action_horizon=meta["action_horizon"])
        self.n = 0

    def reset(self):
        self.broker.reset()
        self.n = 0

    def act(self, obs, instruction):
        if self.broker._last_results is None:
            self.n += 1
        req = {k: obs[k] for k in self.KEYS}
        req["prompt"] = instruction
        return np.asarray(self.broker.infer(req)["actions"])

    def queries(self):
        return self.n


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", required=True, help="suite/name")
    ap.add_argument("--inits", required=True, help="comma-separated official init-state indices")
    ap.add_argument("--via", choices=["wheel", "server"], required=True)
    ap.add_argument("--policy", help="policy directory (with --via wheel)")
    ap.add_argument("--port", type=int, help="vla serve's port (with --via server)")
    ap.add_argument("--max-steps", type=int, default=350)
    ap.add_argument("--image-size", type=int, default=128)
    ap.add_argument("--fast-render", action="store_true")
    a = ap.parse_args()

    from libero.libero import benchmark, get_libero_path
    from libero.libero.envs import OffScreenRenderEnv

    suite, name = a.task.split("/", 1)
    bench = benchmark.get_benchmark_dict()[suite]()
    idx = [t.name for t in bench.tasks].index(name)
    task = bench.get_task(idx)
    bddl = os.path.join(get_libero_path("bddl_files"), task.problem_folder, task.bddl_file)
    init_states = bench.get_task_init_states(idx)
    kwargs = dict(bddl_file_name=bddl, camera_heights=a.image_size, camera_widths=a.image_size,
                  camera_names=["agentview", "robot0_eye_in_hand"])
    if a.fast_render:
        kwargs["hard_reset"] = False
    env = OffScreenRenderEnv(**kwargs)
    fixtures = fixture_xml_poses(env) if a.fast_render else []
    policy = WheelPolicy(a.policy) if a.via == "wheel" else ServerPolicy(a.port)
    for init in [int(i) for i in a.inits.split(",")]:
        obs = reset(env, init_states[init], a.fast_render, a.image_size, fixtures)
        policy.reset()
        actions, success, steps = [], False, 0
        for t in range(1, a.max_steps + 1):
            act = policy.act(obs, task.language)
            actions.append([float(v) for v in act])
            obs, _, done, _ = env.step(np.asarray(act, dtype=np.float64))
            steps = t
            if done:
                success = True
                break
        print(json.dumps({"task": a.task, "init": init, "success": success, "steps": steps,
                          "queries": policy.queries(), "actions": actions}), flush=True)
    env.close()


if __name__ == "__main__":
    sys.exit(main())
