"""The data contract morphgym writes: the privileged state's table, the dataset format and version.

The one morphgym-side schema: the env's ``privileged`` observation, the dataset writer and the
collector read it here. ``prism/schema.py`` mirrors it (prism may not import morphgym), and
``tests/envs/test_task_table.py`` holds the two equal. The dataset layout is docs/dataset.md.
"""

from __future__ import annotations

from typing import Final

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

#: Value of the ``format`` root attribute of every dataset file.
FORMAT: Final[str] = "morphgym-dataset"
#: Value of the ``format_version`` root attribute; 2: privileged ``ee_cmd``.
FORMAT_VERSION: Final[int] = 2
