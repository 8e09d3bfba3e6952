"""Type stubs of the Rust extension (see the package docstring for the whole picture)."""
from os import PathLike
from typing import Any, Dict, List, Mapping, Optional, Union

import numpy as np
import numpy.typing as npt

class VlaError(Exception):
    """An error of the vla-lt library; the message is the Rust error's (files, fields)."""

class ObservationError(VlaError):
    """An observation the policy cannot take: a missing key, a wrong shape or dtype, a NaN."""

Observation = Mapping[str, Any]

class Policy:
    """A trained vla-lt policy with its checkpoint's preprocessing and chunk execution."""

    @staticmethod
    def load(path: Union[str, "PathLike[str]"], images: str = "raw", threads: Optional[int] = None) -> "Policy":
        """Load a policy directory: a checkpoint ``ckpt-<step>/``, a ``vla export`` directory
        (``models/core-full``), a run directory (its ``last``), or a ``last`` / ``best`` file.

        ``images``: ``"raw"`` (default) takes frames as LIBERO's environments render them and
        its HDF5 demos store them, upside down (robosuite's OpenGL origin), and flips them on
        both axes, as the bridge does for ``vla eval``; ``"upright"`` takes frames already
        flipped (e.g. what ``read_demo`` returns, or openpi's LIBERO client sends).
        ``threads``: matrix-product threads (default all cores; the first load in a process
        decides). Raises ``VlaError`` naming the file for a missing or malformed file."""

    def reset(self) -> None:
        """Start a new episode: drop the queued actions of ``act`` (and an ensemble buffer)."""

    def predict(self, obs: Observation, instruction: str) -> npt.NDArray[np.float32]:
        """The chunk the policy predicts for one observation: shape (K, 7), OSC_POSE deltas
        and the gripper (-1 open, +1 close), K = ``chunk``.

        ``obs`` holds LIBERO's keys: ``agentview_image`` (N, N, 3) uint8 and, for a policy with
        the wrist camera, ``robot0_eye_in_hand_image`` (same size); ``robot0_eef_pos`` (3),
        ``robot0_eef_quat`` (4, x y z w) and ``robot0_gripper_qpos`` (2). Render at
        ``metadata["render_size"]`` (the checkpoint's evaluation size) with the checkpoint's
        render mode (``metadata["fast_render"]``) for the frames training saw; other square
        sizes are resized as the loader resizes. ``instruction`` is LIBERO's task language
        (reworded as in training when the run used APA instruction formatting).
        Raises ``ObservationError`` for a missing key, a wrong shape or dtype, a NaN state."""

    def act(self, obs: Observation, instruction: str) -> npt.NDArray[np.float32]:
        """The next action, shape (7,), executing chunks as the checkpoint's evaluation does
        (the first H of each chunk, H = ``action_horizon``, then a new query; or ACT ensembling
        when the checkpoint says so). Call ``reset()`` at the start of every episode."""

    @property
    def will_query(self) -> bool:
        """Whether the next ``act`` runs the model (so reads the observation's pixels)."""

    @property
    def queries(self) -> int:
        """Model queries since the last ``reset``."""

    @property
    def chunk(self) -> int:
        """K, actions per prediction."""

    @property
    def action_horizon(self) -> Optional[int]:
        """H, actions of a chunk ``act`` executes before querying again (None: ensembling)."""

    @property
    def images(self) -> str:
        """``"raw"`` or ``"upright"``: how frames are expected."""

    @property
    def path(self) -> str:
        """The checkpoint directory loaded."""

    @property
    def metadata(self) -> Dict[str, Any]:
        """What a client needs: chunk, action_horizon, execution, model_image_size,
        render_size, fast_render, use_wrist, use_proprio, instructions (``original`` / ``apa``);
        the same dict ``vla serve`` sends on connect."""

def tasks(spec: str = "core") -> List[Dict[str, Any]]:
    """The tasks of a task set (``core``, ``core:1,8``, ``core:2-5``, ``pretrain``, ``all``, or
    ``suite/name`` lists): id, suite, suite_index, name, instruction, primary_object, target,
    and for LIBERO-Core tasks core_index (Table 1) and the full / lt / lt_shuffled counts."""

def demo_info(path: Union[str, "PathLike[str]"]) -> Dict[str, Any]:
    """A LIBERO HDF5 file's demos (names, lengths) and task (language_instruction,
    problem_name, bddl_file_name)."""

def read_demo(path: Union[str, "PathLike[str]"], demo: Union[int, str, None] = None, upright: bool = True) -> Dict[str, Any]:
    """One demonstration (index or name, default the first) as numpy arrays under LIBERO's
    names: actions (T, 7), agentview_rgb (T, H, W, 3) uint8, eye_in_hand_rgb, ee_states (T, 6),
    gripper_states (T, 2), joint_states (T, 7), robot_states, states (T, D), rewards, dones,
    init_state, model_file, language_instruction. Frames are upright whatever the file's
    convention; ``upright=False`` gives LIBERO's rendering convention (upside down)."""
