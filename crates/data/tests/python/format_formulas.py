"""Value formulas shared with crates/data/tests/format_support/mod.rs: every array value of a
test demo is a function of (demo, step, column), so each side can check the other's file."""
import numpy as np

STATE_DIM = 11
INSTRUCTION = "put the black bowl on the plate"


def upright_frames(d, t, h, w, wrist=False):
    s = np.arange(t).reshape(t, 1, 1, 1)
    y = np.arange(h).reshape(1, h, 1, 1)
    x = np.arange(w).reshape(1, 1, w, 1)
    c = np.arange(3).reshape(1, 1, 1, 3)
    px = ((y * 7 + x * 3 + c * 50 + s * 11 + d * 5) % 256).astype(np.uint8)
    return (255 - px).astype(np.uint8) if wrist else px


def actions(d, t):
    s = np.arange(t).reshape(t, 1)
    j = np.arange(7).reshape(1, 7)
    return d + s * 0.01 + j * 0.1


def states(d, t):
    s = np.arange(t).reshape(t, 1)
    j = np.arange(STATE_DIM).reshape(1, STATE_DIM)
    return d * 100.0 + s + j * 0.001


def prop(d, t, n, base):
    s = np.arange(t).reshape(t, 1)
    j = np.arange(n).reshape(1, n)
    return base + d * 0.5 + s * 0.25 + j * 0.125
