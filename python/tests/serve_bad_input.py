"""Bad input to `vla serve`, through openpi's client and raw websockets: each request that cannot
be served is answered with a message to that client, and the server keeps serving everyone.
Prints one line per check and `all checks passed`."""
import argparse
import contextlib
import threading
import urllib.request

import numpy as np
import websockets.sync.client as ws_client
from openpi_client import msgpack_numpy, websocket_client_policy


def good(seed=0):
    rng = np.random.default_rng(seed)
    return {
        "agentview_image": rng.integers(0, 256, (128, 128, 3), dtype=np.uint8),
        "robot0_eye_in_hand_image": rng.integers(0, 256, (128, 128, 3), dtype=np.uint8),
        "robot0_eef_pos": np.array([-0.2, 0.0, 1.1]),
        "robot0_eef_quat": np.array([1.0, 0.0, 0.0, 0.0]),
        "robot0_gripper_qpos": np.array([0.04, -0.04]),
        "prompt": "put the bowl on top of the cabinet",
    }


def expect_error(client, obs, *needles):
    try:
        client.infer(obs)
    except RuntimeError as e:
        msg = str(e)
        assert all(n in msg for n in needles), f"expected {needles} in {msg!r}"
        return msg.splitlines()[-1]
    raise AssertionError(f"no error for a request that should fail ({needles})")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--port", type=int, required=True)
    ap.add_argument("--queue", type=int, required=True)
    a = ap.parse_args()
    uri = f"ws://127.0.0.1:{a.port}"

    with urllib.request.urlopen(f"http://127.0.0.1:{a.port}/healthz") as r:
        assert r.status == 200 and r.read() == b"OK\n"
    print("health check: 200 OK")

    A = websocket_client_policy.WebsocketClientPolicy(host="127.0.0.1", port=a.port)
    meta = A.get_server_metadata()
    assert meta["chunk"] == 8 and meta["action_dim"] == 7, meta
    print(f"metadata on connect: {meta}")
    base = A.infer(good())["actions"]
    assert base.shape == (8, 7) and base.dtype == np.float32, (base.shape, base.dtype)
    print(f"a good request: actions {base.shape} {base.dtype}")

    def still_serving(label):
        again = A.infer(good())["actions"]
        assert np.array_equal(again, base), f"{label}: the same observation got other actions"

    o = good()
    o["agentview_image"] = np.zeros((64, 64, 4), dtype=np.uint8)
    print("wrong image shape ->", expect_error(A, o, "agentview_image has shape", "[64, 64, 4]"))
    still_serving("after a wrong shape")
    o = good()
    o["agentview_image"] = o["agentview_image"].astype(np.float32)
    print("wrong image dtype ->", expect_error(A, o, "agentview_image has dtype <f4"))
    o = good()
    del o["robot0_eef_pos"]
    print("missing key ->", expect_error(A, o, "missing key robot0_eef_pos"))
    o = good()
    del o["prompt"]
    print("missing prompt ->", expect_error(A, o, "missing key prompt"))
    o = good()
    o["robot0_eef_pos"] = np.array([0.0, np.nan, 1.0])
    print("NaN state ->", expect_error(A, o, "robot0_eef_pos[1] is NaN"))
    still_serving("after bad input")
    print("the same client is served again after each error, with the same actions")

    # A client that sends a request and leaves before the answer.
    with ws_client.connect(uri, compression=None, max_size=None) as B:
        B.recv()
        B.send(msgpack_numpy.packb(good(1)))
    still_serving("after a client disconnected mid-request")
    C = websocket_client_policy.WebsocketClientPolicy(host="127.0.0.1", port=a.port)
    assert C.infer(good())["actions"].shape == (8, 7)
    print("a client disconnecting mid-request: the others and a new client are served")

    # Many requests at once against a queue of `--queue`: the overflow is refused with a message.
    n = 8
    stack = contextlib.ExitStack()
    conns = [stack.enter_context(ws_client.connect(uri, compression=None, max_size=None)) for _ in range(n)]
    for c in conns:
        c.recv()
    payload = msgpack_numpy.packb(good(2))
    go = threading.Barrier(n)

    def fire(c):
        go.wait()
        c.send(payload)

    threads = [threading.Thread(target=fire, args=(c,)) for c in conns]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    answers = [c.recv() for c in conns]
    refused = [x for x in answers if isinstance(x, str)]
    served = [x for x in answers if not isinstance(x, str)]
    for r in refused:
        assert "server busy" in r and f"--queue {a.queue}" in r, r
    for s in served:
        assert msgpack_numpy.unpackb(s)["actions"].shape == (8, 7)
    assert served and refused, f"{len(served)} served, {len(refused)} refused of {n} simultaneous requests"
    print(f"{n} simultaneous requests, queue {a.queue}: {len(served)} served, {len(refused)} refused: {refused[0]!r}")
    stack.close()
    still_serving("after the overflow")
    print("all checks passed")


if __name__ == "__main__":
    main()
