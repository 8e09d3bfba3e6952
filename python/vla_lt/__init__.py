"""vla-lt policies from Python.

A policy trained by vla-lt (a checkpoint ``runs/<run>/ckpt-<step>``, a run directory, or a
``vla export`` directory such as ``models/core-full``) runs here with exactly the code
``vla eval`` runs: the same preprocessing (image orientation and resize, proprio
standardisation, instruction wording), the same decoding and the same chunk execution.

    import vla_lt
    policy = vla_lt.Policy.load("models/core-full")
    policy.reset()                                   # a new episode
    action = policy.act(obs, "pick up the black bowl ...")   # obs: a LIBERO env observation

``Policy.predict(obs, instruction)`` returns the whole chunk, shape (K, 7). Observations use
LIBERO's keys (``agentview_image``, ``robot0_eye_in_hand_image``, ``robot0_eef_pos``,
``robot0_eef_quat``, ``robot0_gripper_qpos``); by default frames are taken as LIBERO renders
them (upside down), ``images="upright"`` for frames already flipped on both axes.

Also here: ``read_demo`` / ``demo_info`` (LIBERO HDF5 demonstrations into numpy) and ``tasks``
(the task registry: LIBERO-Core with its FULL / LT counts, the pretraining set, suites).
Errors raise ``VlaError`` (``ObservationError`` for bad observations) with the Rust message.
The GIL is released while the model runs.
"""
from ._native import ObservationError, Policy, VlaError, demo_info, read_demo, tasks

__all__ = ["Policy", "VlaError", "ObservationError", "read_demo", "demo_info", "tasks"]
__version__ = "0.1.0"
