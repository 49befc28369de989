"""Place: carry the held object into the open cabinet and release it there."""

from __future__ import annotations

from typing import TYPE_CHECKING

import mujoco
import numpy as np

from morphgym import constants as C
from morphgym.spatial import QUAT_FORWARD, down_quat, place_quat
from morphgym.tasks.base import Task

if TYPE_CHECKING:
    from morphgym.scene import Scene
    from morphgym.writer import SceneWriter

RELEASE_HOLD_STEPS = 10  # steps the released cube must stay inside: the episode's last ~1/4


class PlaceTask(Task):
    """Initial state: one cabinet drawn as the goal with its door open (1.4–1.7 rad), the other
    closed; the arm holding the cube above the table, gripper down. Success: the cube inside the goal
    cabinet and no finger touching it (released) for more than ``hold_steps`` steps. ``ee_goal``:
    the release pose inside the cabinet (gripper pointing in, tilted ``PLACE_TILT`` down).

    The hold (since 2026-12-17; before, the first released step ended the episode) makes "released"
    mean the hand has let go and the cube stays, and it gives the demonstrations more than one frame
    of the open-fingers label: with one, BC never opened the hand
    (docs/notebook/onboard-manipulation.md, "π_R on the manipulation tasks")."""

    name = "place"
    index = 2
    hold_steps = RELEASE_HOLD_STEPS

    def setup(self, writer: SceneWriter, rng: np.random.Generator) -> None:
        self.cabinet = int(rng.integers(len(C.CABINET_NAMES)))
        writer.set_doors({self.cabinet: rng.uniform(*C.PLACE_DOOR_OPEN)})
        hold = np.array(
            [
                rng.uniform(*C.PLACE_HOLD_X),
                rng.uniform(*C.PLACE_HOLD_Y),
                C.TABLE_HEIGHT + rng.uniform(*C.PLACE_HOLD_HEIGHT),
            ]
        )
        hand_yaw = rng.uniform(-C.PLACE_START_YAW, C.PLACE_START_YAW)
        writer.place_arm(hold, down_quat(hand_yaw), home="down")
        writer.hold_object()

    def ee_goal(self, scene: Scene, data: mujoco.MjData) -> np.ndarray:
        center = scene.interior_center(data, self.cabinet)
        floor = C.TABLE_HEIGHT + C.CABINET_WALL
        release_z = floor + C.OBJECT_HALF + C.PLACE_CLEARANCE
        return np.concatenate([[center[0], center[1], release_z], place_quat()])

    def condition(self, scene: Scene, data: mujoco.MjData) -> tuple[bool, dict[str, float]]:
        obj = scene.object_pose(data)[:3]
        inside = scene.inside_cabinet(data, self.cabinet, obj)
        touching = scene.finger_contact(data)
        return inside and not touching, {
            "object_inside": float(inside),
            "touching": float(touching),
            # how far the cube is from the goal cabinet's interior centre [m]
            "cabinet_distance": float(
                np.linalg.norm(obj - scene.interior_center(data, self.cabinet))
            ),
        }


# Used by the close task: the ee just outside the goal cabinet after a release.
def post_place_pose(center: np.ndarray) -> np.ndarray:
    front = C.CABINET_CENTERS_XY[0][0] - C.CABINET_SIZE[0] / 2
    x = front - C.POST_PLACE_STANDOFF
    return np.concatenate([[x, center[1], C.TABLE_HEIGHT + C.POST_PLACE_HEIGHT], QUAT_FORWARD])
