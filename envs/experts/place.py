"""Place expert: carry to the open cabinet turning the gripper horizontal, insert, release, retract."""

from __future__ import annotations

import numpy as np

from morphgym import constants as C
from morphgym.errors import EnvConfigError
from morphgym.experts.base import STAY, Expert, Waypoint
from morphgym.spatial import place_quat

INSERT_HEIGHT = C.TABLE_HEIGHT + C.CABINET_WALL + C.OBJECT_HALF + 0.02  # grasp point inside [m]
PRE_INSERT = 0.12  # stand-off in front of the opening [m]
#: How near the insertion point the hand must come before the release [m] (the default). With a
#: loaded arm the hand lags its command by 1-3 cm there, and the expert creeps for many steps,
#: fingers closed, before it lets go: ~940 such frames in 161 demonstrations, which a one-frame
#: policy imitates (π_P never lets go). ``RELEASE_EARLY`` (3 cm; the cube lands inside all the same,
#: 32/32 human, 22/32 random designs) fixes π_P's place but cost π_R on three training seeds
#: (docs/notebook/onboard-manipulation.md, "Perturbed frames on the manipulation tasks"), so it is
#: an option (``magic collect --insert-tol 0.03``), not the default.
INSERT_TOL = 0.012
RELEASE_EARLY = 0.03


def check_insert_tol(insert_tol: float, task: str) -> float:
    """``insert_tol`` as the place expert's release distance [m], in (0, 0.1]; else an error that
    names it (also when given for another task)."""
    if task != "place" or not 0 < insert_tol <= 0.1:
        raise EnvConfigError(
            f"insert_tol={insert_tol} is the place expert's release distance in (0, 0.1] m; "
            f"got it for task {task!r}"
        )
    return float(insert_tol)


def cabinet_front(index: int) -> float:
    """x of the cabinet's open front [m]."""
    return C.CABINET_CENTERS_XY[index][0] - C.CABINET_SIZE[0] / 2


class PlaceExpert(Expert):
    """Waypoints through the middle of the opening; dropping the cube on the way is ``grasp_slip``."""

    rotation_speed = 0.08  # turning the held cube gently keeps it in the fingers [rad/step]
    insert_tol = INSERT_TOL  # make_expert(env, insert_tol=...) sets another

    def make_plan(self) -> list[Waypoint]:
        env = self.env
        cab = env.task.cabinet
        cx, cy = C.CABINET_CENTERS_XY[cab]
        q = place_quat()
        front = np.array([cabinet_front(cab) - PRE_INSERT, cy, INSERT_HEIGHT])
        inside = np.array([cx + 0.01, cy, INSERT_HEIGHT])
        return [
            # The gripper turns horizontal on the way: turning in place near the body folds long
            # arms into their joint limits.
            Waypoint(
                front, q, 0.0, speed=0.03, tol=0.015, angle_tol=0.08, timeout=110, name="carry"
            ),
            Waypoint(
                inside, q, 0.0, speed=0.02, tol=self.insert_tol, angle_tol=0.08, name="insert"
            ),
            Waypoint(inside, q, 1.0, tol=0.05, angle_tol=0.3, hold=6, timeout=20, name="release"),
            Waypoint(front, q, 1.0, speed=0.02, tol=0.02, hold=STAY, name="retract"),
        ]

    def check_grasp(self) -> None:
        carrying = self._k < 2
        if (
            carrying
            and self.result.failure is None
            and not self.env.scene.finger_contact(self.env.data)
        ):
            self.result.failure = "grasp_slip"
            self.result.failed_waypoint = self.plan[self._k].name
