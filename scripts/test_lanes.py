#!/usr/bin/env python3
"""Runs the workspace's test binaries in parallel lanes (what `scripts/test.sh` uses).

Why: `cargo test` runs its test binaries one after another, and most of ours drive one LIBERO
process at a time (~1.15 of the 2 cores on average: `select_checkpoints` used 416 CPU-seconds
in 361 s of wall time; docs/measured.md), so on 2 cores the whole suite took 36 minutes with a core
half idle (in two lanes: 1,103 s instead of 2,152 s). This builds every test binary with
`cargo test --no-run` (the same arguments), then runs them LANES at a time (default: the CPU
count), longest first, each exactly as cargo would: in its package's directory, with CARGO and
CARGO_MANIFEST_DIR set, and the test arguments (default `--include-ignored`). A binary's output
is printed whole when it ends (never interleaved), with its wall time; a table of all wall times
closes the run and is kept in `<target>/test-times.tsv`, whose figures order the next run (on a
fresh clone: HINT_S below).

Usage: scripts/test_lanes.py [CARGO ARGS...] [-- TEST ARGS...]
       e.g. scripts/test_lanes.py --release --workspace -- --include-ignored
Environment: TEST_LANES (default: the CPU count). Exit status 1 if any binary failed, could not
be run, or did not report a result (no libtest `test result:` line, or no row at all).
"""
import json
import os
import subprocess
import sys
import threading
import time

# Wall seconds of the slowest binaries in two lanes on 2 cores (docs/measured.md): the order of a run
# that has no test-times.tsv yet. Binaries not named here run first.
HINT_S = {
    "apa_pipeline": 282, "datagen_e2e": 235, "sim_loop_equivalence": 200, "python_policy": 183,
    "campaign": 169, "sim_bridge": 137, "render_profiles": 85, "faults": 72, "input_alignment": 60,
    "train_e2e": 60, "select_checkpoints": 57, "expert_core": 57, "pipeline": 47, "scene_cache": 40,
    "eval_shards": 35, "frames_on_demand": 31, "lerobot_interop": 30, "other_suites": 24,
    "eval_harness": 19, "eval_errors": 19, "perturbed_scenes": 15, "widened_layouts": 12,
    "sim_workers": 10, "kv_cache": 9, "export_policy": 5, "overfit": 6,
    "format_python": 2, "gradients": 2,
}


def split_args(argv):
    if "--" in argv:
        i = argv.index("--")
        return argv[:i], argv[i + 1:]
    return argv, ["--include-ignored"]


def build(cargo, cargo_args):
    """`cargo test --no-run`: the (name, executable, package dir, src path) of every test binary."""
    cmd = [cargo, "test", "--no-run", "--message-format=json-render-diagnostics", *cargo_args]
    p = subprocess.run(cmd, stdout=subprocess.PIPE, text=True)
    if p.returncode != 0:
        sys.exit(f"[test] {' '.join(cmd)} failed (exit {p.returncode})")
    bins, target_dir = [], None
    for line in p.stdout.splitlines():
        try:
            m = json.loads(line)
        except json.JSONDecodeError:
            continue
        if m.get("reason") == "compiler-artifact" and m.get("profile", {}).get("test") and m.get("executable"):
            t = m["target"]
            name = t["name"] if "lib" not in t["kind"] and "bin" not in t["kind"] else f"{t['name']} ({t['kind'][0]})"
            src = os.path.relpath(t["src_path"], os.path.dirname(m["manifest_path"]))
            bins.append((name, m["executable"], os.path.dirname(m["manifest_path"]), src))
            target_dir = target_dir or os.path.dirname(os.path.dirname(os.path.dirname(m["executable"])))
    return bins, target_dir


def load_times(path):
    times = {}
    try:
        with open(path) as f:
            for line in f:
                name, _, secs = line.rstrip("\n").rpartition("\t")
                times[name] = float(secs)
    except (OSError, ValueError):
        pass
    return times


def run_binary(cmd, cwd, env, listing=False):
    """Runs one test binary: (exit status, output, why it failed). A binary that could not be
    started, or that exits 0 without libtest's `test result:` line, fails (status 1): a test run
    passes only on a result it reported."""
    try:
        p = subprocess.run(cmd, cwd=cwd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                           text=True, errors="replace")
    except (OSError, subprocess.SubprocessError) as e:
        return 1, "", f"could not run it: {e}"
    if p.returncode != 0:
        return p.returncode, p.stdout, f"exit {p.returncode}"
    if not listing and "test result: " not in p.stdout:
        return 1, p.stdout, "exit 0 without a `test result:` line"
    return 0, p.stdout, ""


def main():
    cargo_args, test_args = split_args(sys.argv[1:])
    cargo = os.environ.get("CARGO", "cargo")
    bins, target_dir = build(cargo, cargo_args)
    if not bins:
        sys.exit("[test] cargo built no test binary")
    times_path = os.path.join(target_dir, "test-times.tsv")
    recorded = load_times(times_path)
    known = {**HINT_S, **recorded}
    # Longest first (unknown ones before everything), so the lanes end together.
    bins.sort(key=lambda b: -known.get(b[0], float("inf")))
    lanes = max(1, int(os.environ.get("TEST_LANES", os.cpu_count() or 1)))
    print(f"[test] {len(bins)} test binaries in {lanes} lanes, longest first", flush=True)

    queue, lock, results = list(bins), threading.Lock(), []

    def lane():
        while True:
            with lock:
                if not queue:
                    return
                name, exe, pkg_dir, src = queue.pop(0)
            env = {**os.environ, "CARGO": cargo, "CARGO_MANIFEST_DIR": pkg_dir}
            t0 = time.monotonic()
            rc, out, why = run_binary([exe, *test_args], pkg_dir, env, listing="--list" in test_args)
            secs = time.monotonic() - t0
            with lock:
                results.append((name, secs, rc))
                print(f"     Running {src} ({os.path.relpath(exe)}) — {secs:.0f} s"
                      f"{'' if rc == 0 else f', FAILED ({why})'}\n{out}", flush=True)

    t0 = time.monotonic()
    threads = [threading.Thread(target=lane) for _ in range(lanes)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    wall = time.monotonic() - t0

    # A lane that died, or a binary never started, leaves no row: that is a failure, not a pass.
    ran = {r[0] for r in results}
    results.extend((b[0], 0.0, None) for b in bins if b[0] not in ran)
    results.sort(key=lambda r: -r[1])
    print(f"[test] wall time per binary ({lanes} lanes, {wall:.0f} s in all):")
    for name, secs, rc in results:
        print(f"[test]   {secs:7.1f} s  {name}{'' if rc == 0 else '  FAILED' if rc is not None else '  DID NOT REPORT'}")
    # Kept for the next run's order: this run's passing binaries, earlier figures for the rest
    # (not from a run with a filter or --list, whose times say nothing of a whole binary).
    if all(a == "--include-ignored" for a in test_args):
        times = {**recorded, **{n: s for n, s, rc in results if rc == 0}}
        tmp = times_path + ".tmp"
        with open(tmp, "w") as f:
            f.writelines(f"{n}\t{s:.1f}\n" for n, s in sorted(times.items(), key=lambda x: -x[1]))
        os.replace(tmp, times_path)
    failed = [n for n, _, rc in results if rc != 0]
    if failed:
        print(f"[test] FAILED: {', '.join(failed)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
