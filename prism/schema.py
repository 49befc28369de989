"""The data contract `prism` reads: the dataset schema of `docs/dataset.md` and the env observation.

One place for the names and widths, so the dataset reader, the statistics and `Policy.act` agree.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from prism.errors import ObservationError

DATASET_FORMAT = "morphgym-dataset"
"""Value of the `format` root attribute of every dataset file."""

DATASET_FORMAT_VERSION = 3  # 2: privileged ee_cmd; 3: obs_final
"""The `format_version` morphgym writes now (`morphgym.schema.FORMAT_VERSION`)."""
DATASET_FORMAT_VERSIONS = (2, 3)
"""The versions this reader reads, alike: 3 only adds `obs_final`, which training does not read."""

TASKS = ("reach", "pick", "place", "close")
"""Task names in the order of the one-hot `task` observation."""

PRIVILEGED_SIZES: dict[str, int] = {
    "joints": 8,  # 7 arm joint angles [rad] + gripper aperture [m]
    "ee": 9,  # ee position [m], quat wxyz, two finger positions [m]
    "ee_goal": 7,  # target ee pose: xyz [m], quat wxyz
    "object": 7,  # object position [m], quat wxyz
    "contact": 2,  # finger–object contact flag, ee–object distance [m]
    "cabinet": 2,  # door opening of the left and right cabinet [rad]
    "ee_cmd": 7,  # commanded ee pose the next action moves (IK anchor): xyz [m], quat wxyz
}
"""Privileged keys in the order they are flattened, with their widths: ``morphgym.env``'s table
(the writer's), copied because prism may not import morphgym; a test holds the two equal."""
PRIVILEGED_KEYS: tuple[str, ...] = tuple(PRIVILEGED_SIZES)
"""The privileged keys in that order (the same names and types as ``morphgym.env``'s)."""

PRIVILEGED_DIM = sum(PRIVILEGED_SIZES.values())  # 42
GOAL_DIM = 7  # reach goal pose: xyz [m], quat wxyz; zeros for other tasks
TASK_DIM = len(TASKS)
MORPH_DIM = 7  # link deltas [m], torso … gripper
MORPH_DIMS = (7, 10)
"""The widths a dataset's ``morph`` may have: the seven links, or (beyond the paper, collected with
``--camera-design``) the links and the camera mount's three deltas after them; one dataset holds
one width, and a policy acts on the width it was trained on."""
ACTION_DIM = 8  # dx, dy, dz [m], delta quaternion wxyz, finger (0 closed … 1 open)

ACTION_XYZ = slice(0, 3)
ACTION_QUAT = slice(3, 7)
ACTION_FINGER = slice(7, 8)


def privileged_columns(keys: tuple[str, ...]) -> list[int]:
    """Columns of the flat `(…, 42)` privileged vector that hold `keys`, in the order given."""
    starts, start = {}, 0
    for key, width in PRIVILEGED_SIZES.items():
        starts[key] = range(start, start + width)
        start += width
    return [column for key in keys for column in starts[key]]


LOWDIM_WIDTHS: dict[str, int] = {
    "goal": GOAL_DIM,
    "task": TASK_DIM,
    "morph": MORPH_DIM,
    "privileged": PRIVILEGED_DIM,
}
"""Flat low-dimensional inputs of a batch, with their widths."""


def flatten_privileged(privileged: Mapping[str, np.ndarray]) -> np.ndarray:
    """Concatenate a privileged dict in the order of `PRIVILEGED_KEYS`.

    Args:
        privileged: arrays `(..., width)` by key, as in the env's `privileged` observation.

    Returns:
        `(..., 42)` float32.
    """
    missing = [k for k in PRIVILEGED_KEYS if k not in privileged]
    if missing:
        raise ObservationError(
            f"privileged observation lacks {missing}; it needs {list(PRIVILEGED_KEYS)}"
        )
    parts = []
    for key, width in PRIVILEGED_SIZES.items():
        part = np.asarray(privileged[key], dtype=np.float32)
        if part.shape[-1:] != (width,):
            raise ObservationError(
                f"privileged[{key!r}] has shape {part.shape}; its last axis must be {width}"
            )
        parts.append(part)
    return np.concatenate(parts, axis=-1)
