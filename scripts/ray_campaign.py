"""Ray driver of `vla campaign run FILE --ray ADDRESS` (crates/train/src/cmd/campaign/ray.rs).

Reads the expanded plan the Rust command writes (STATE/plan.json: every step's name, the steps
it needs and its CPUs) and submits each step as one Ray task with ``num_cpus`` of the step, its
dependencies passed as the object refs of the tasks it needs, so Ray starts a step only once
they have finished and fails it when one of them failed. A task runs ``vla campaign step FILE
NAME`` in the campaign's working directory, which must be shared by every node: the Rust
command skips a complete step, runs the program and logs the attempt, so the completeness
checks, the resume rules and the timings are the same as in a local run. Evaluation shards are
steps of their own, so they fan out over the cluster's CPUs and their merge waits for all.

Runs under the Ray venv (scripts/setup_ray.sh); nothing else in the project imports Ray.
"""

import argparse
import json
import os
import subprocess
import sys

import ray


@ray.remote
def run_step(vla, cwd, argv_tail, name, *needs):
    # `needs` are the results of the tasks this step depends on: Ray passes them resolved, so
    # this body starts only once they all succeeded.
    del needs
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV")}
    r = subprocess.run([vla, "campaign", "step", *argv_tail[:1], name, *argv_tail[1:]], cwd=cwd, env=env)
    if r.returncode != 0:
        raise RuntimeError(f"step {name} failed (exit {r.returncode})")
    return name


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--plan", required=True, help="STATE/plan.json written by vla campaign run --ray")
    p.add_argument("--address", required=True, help="a Ray address, or 'local' to start one in this process")
    a = p.parse_args()
    with open(a.plan) as f:
        plan = json.load(f)
    if a.address == "local":
        # A one-node cluster for this campaign alone, gone when it ends; its session files under
        # $VLA_RAY_TEMP_DIR when set. The steps pass files, not objects: a small object store.
        extra = {"_temp_dir": os.environ["VLA_RAY_TEMP_DIR"]} if os.environ.get("VLA_RAY_TEMP_DIR") else {}
        ray.init(include_dashboard=False, log_to_driver=True, object_store_memory=100 * 1024 * 1024, **extra)
    else:
        ray.init(address=a.address, log_to_driver=True)
    total_cpus = int(ray.cluster_resources().get("CPU", 1))
    tail = [plan["file"], *plan["extra_args"]]
    refs = {}
    for s in plan["steps"]:
        # A step asking for more CPUs than the cluster has would never be scheduled.
        cpus = max(1, min(int(s["cpus"]), total_cpus))
        deps = [refs[n] for n in s["needs"]]
        refs[s["name"]] = run_step.options(num_cpus=cpus, name=s["name"], max_retries=0).remote(
            plan["vla"], plan["cwd"], tail, s["name"], *deps
        )
    names = {r: n for n, r in refs.items()}
    pending, failed = list(refs.values()), []
    while pending:
        ready, pending = ray.wait(pending, num_returns=1)
        try:
            print(f"[ray] finished {ray.get(ready[0])}", flush=True)
        except ray.exceptions.RayError as e:
            failed.append(names[ready[0]])
            print(f"[ray] {names[ready[0]]} did not finish: {str(e).splitlines()[0]}", file=sys.stderr, flush=True)
    ray.shutdown()
    if failed:
        print(f"[ray] {len(failed)} of {len(refs)} steps did not finish: {', '.join(failed)}", file=sys.stderr)
        sys.exit(1)
    print(f"[ray] all {len(refs)} steps finished", flush=True)


if __name__ == "__main__":
    main()
