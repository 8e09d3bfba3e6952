"""Inference latency per chunk (one query of K actions, batch 1) of one policy, three ways, in
one run on this machine: inside `vla eval`'s process (the Rust example `bench_eval_policy`: the
same `VlaSource` query the evaluation runs), from Python through the `vla_lt` wheel
(`Policy.predict`), and through `vla serve` with openpi's client (round trip on localhost,
1 and 4 concurrent clients). Prints median and p99 per way, and the load.

    .venv/bin/python python/bench/latency.py [--policy models/core-full] [--n 200]

Needs `cargo build --release -p train --bins --example bench_eval_policy` and the wheel
(`scripts/setup.sh`)."""
import argparse
import os
import re
import subprocess
import threading
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def load():
    return open("/proc/loadavg").read().split()[:3]


def stats(ms):
    ms = np.sort(np.asarray(ms))
    return float(np.median(ms)), float(ms[min(len(ms) - 1, int(round(0.99 * (len(ms) - 1))))])


def obs(i, rng):
    return {
        "agentview_image": rng.integers(0, 256, (128, 128, 3), dtype=np.uint8),
        "robot0_eye_in_hand_image": rng.integers(0, 256, (128, 128, 3), dtype=np.uint8),
        "robot0_eef_pos": np.array([-0.2 + 0.001 * i, 0.0, 1.1]),
        "robot0_eef_quat": np.array([1.0, 0.0, 0.0, 0.0]),
        "robot0_gripper_qpos": np.array([0.04, -0.04]),
    }


def rust_in_process(policy, n):
    exe = os.path.join(ROOT, "target/release/examples/bench_eval_policy")
    out = subprocess.run([exe, policy, "128", str(n)], capture_output=True, text=True, check=True).stdout
    m = re.search(r"p50 ([\d.]+), p90 [\d.]+, p99 ([\d.]+)", out)
    return float(m.group(1)), float(m.group(2))


def python_wheel(policy, n):
    import vla_lt

    p = vla_lt.Policy.load(policy)
    rng = np.random.default_rng(0)
    instr = "put the bowl on top of the cabinet"
    ms = []
    for i in range(n + 10):
        o = obs(i, rng)
        t = time.perf_counter()
        p.predict(o, instr)
        if i >= 10:
            ms.append((time.perf_counter() - t) * 1e3)
    return stats(ms)


def server(policy, n, clients, workers):
    from openpi_client import websocket_client_policy

    proc = subprocess.Popen(
        [os.path.join(ROOT, "target/release/vla"), "serve", "--checkpoint", policy, "--port", "0",
         "--host", "127.0.0.1", "--workers", str(workers), "--queue", "64"],
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        port = int(re.search(r"127\.0\.0\.1:(\d+)", proc.stdout.readline()).group(1))
        per = [[] for _ in range(clients)]

        def run(k):
            c = websocket_client_policy.WebsocketClientPolicy(host="127.0.0.1", port=port)
            rng = np.random.default_rng(k)
            for i in range(n // clients + 5):
                o = obs(i, rng)
                o["prompt"] = "put the bowl on top of the cabinet"
                t = time.perf_counter()
                c.infer(o)
                if i >= 5:
                    per[k].append((time.perf_counter() - t) * 1e3)

        t0 = time.perf_counter()
        th = [threading.Thread(target=run, args=(k,)) for k in range(clients)]
        for t in th:
            t.start()
        for t in th:
            t.join()
        wall = time.perf_counter() - t0
        allms = [x for p in per for x in p]
        med, p99 = stats(allms)
        return med, p99, (len(allms) + 5 * clients) / wall
    finally:
        proc.kill()
        proc.wait()


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--policy", default=os.path.join(ROOT, "models/core-full"))
    ap.add_argument("--n", type=int, default=200)
    a = ap.parse_args()
    print(f"policy {a.policy}, {a.n} queries per way, load before {' '.join(load())}, {os.cpu_count()} cores")
    rows = []
    if os.path.exists(os.path.join(ROOT, "target/release/examples/bench_eval_policy")):
        rows.append(("inside vla eval (Rust, VlaSource)",) + rust_in_process(a.policy, a.n) + (None,))
    else:
        print("target/release/examples/bench_eval_policy not built: no in-process Rust row")
    rows.append(("Python, vla_lt wheel Policy.predict",) + python_wheel(a.policy, a.n) + (None,))
    for clients, workers in [(1, 1), (4, 1), (4, 2)]:
        med, p99, qps = server(a.policy, a.n, clients, workers)
        rows.append((f"vla serve + openpi-client, {clients} client(s), {workers} inference thread(s)", med, p99, qps))
    print(f"{'way':<62} {'median ms':>10} {'p99 ms':>8} {'chunks/s':>9}")
    for name, med, p99, qps in rows:
        print(f"{name:<62} {med:>10.2f} {p99:>8.2f} {('' if qps is None else f'{qps:.1f}'):>9}")
    print(f"load after {' '.join(load())}")


if __name__ == "__main__":
    main()
