"""The data contract morphgym writes: the privileged state's table, the dataset format and version.

The one morphgym-side schema: the env's ``privileged`` observation, the dataset writer and the
collector read it here. ``prism/schema.py`` mirrors it (prism may not import morphgym), and
``tests/envs/test_task_table.py`` holds the two equal. The dataset layout is docs/dataset.md.
"""

from __future__ import annotations

from typing import Final

from morphgym.constants import ARM_JOINT_NAMES

#: Privileged keys in the order of the observation and of the datasets, with their widths.
PRIVILEGED_SIZES: Final[dict[str, int]] = {
    "joints": 8,  # 7 arm joint angles [rad] + gripper aperture [m]
    "ee": 9,  # ee position [m], quat wxyz, two finger positions [m]
    "ee_goal": 7,  # the task's target ee pose: xyz [m], quat wxyz
    "object": 7,  # object position [m], quat wxyz
    "contact": 2,  # finger–object contact flag, ee–object distance [m]
    "cabinet": 2,  # door opening of the left and right cabinet [rad], 0 closed
    "ee_cmd": 7,  # commanded ee pose the next action displaces (IK anchor): xyz [m], quat wxyz
}
#: The privileged keys in that order.
PRIVILEGED_KEYS: Final[tuple[str, ...]] = tuple(PRIVILEGED_SIZES)

#: The names of a pose's seven numbers: position [m], then orientation as a quaternion wxyz.
POSE_NAMES: Final[tuple[str, ...]] = ("x", "y", "z", "qw", "qx", "qy", "qz")
#: The name of each privileged entry, key by key (exports name the flat vector's columns with
#: ``key.name``); the arm joints in ``constants.ARM_JOINT_NAMES`` order.
PRIVILEGED_NAMES: Final[dict[str, tuple[str, ...]]] = {
    "joints": (*ARM_JOINT_NAMES, "aperture"),
    "ee": (*POSE_NAMES, "finger_left", "finger_right"),
    "ee_goal": POSE_NAMES,
    "object": POSE_NAMES,
    "contact": ("finger_contact", "distance"),
    "cabinet": ("left", "right"),
    "ee_cmd": POSE_NAMES,
}

#: Value of the ``format`` root attribute of every dataset file.
FORMAT: Final[str] = "morphgym-dataset"
#: Value of the ``format_version`` root attribute this morphgym writes; 2: privileged ``ee_cmd``,
#: 3: each trajectory's final observation ``obs_final`` (docs/dataset.md, version history).
FORMAT_VERSION: Final[int] = 3
#: The versions this morphgym reads (its exporters; 3 only adds ``obs_final``).
READ_VERSIONS: Final[tuple[int, ...]] = (2, 3)
