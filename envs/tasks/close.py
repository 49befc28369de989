"""Close: retract from the cabinet after placing and push its door shut."""

from __future__ import annotations

from typing import TYPE_CHECKING

import mujoco
import numpy as np

from morphgym import constants as C
from morphgym.spatial import QUAT_FORWARD
from morphgym.tasks.base import Task
from morphgym.tasks.place import post_place_pose

if TYPE_CHECKING:
    from morphgym.scene import Scene
    from morphgym.writer import SceneWriter

CLOSED_TOLERANCE = np.deg2rad(5.0)  # [rad]


class CloseTask(Task):
    """Initial state: the post-placing pose — the cube inside the goal cabinet, its door open
    (1.2–1.6 rad), the gripper open just outside the opening. Success: the goal door within 5° of
    closed. ``ee_goal``: the middle of the closed door's outer face."""

    name = "close"
    index = 3

    def setup(self, writer: SceneWriter, rng: np.random.Generator) -> None:
        self.cabinet = int(rng.integers(len(C.CABINET_NAMES)))
        writer.set_doors({self.cabinet: rng.uniform(*C.CLOSE_DOOR_OPEN)})
        writer.forward()
        center = writer.scene.interior_center(writer.data, self.cabinet)
        floor = C.TABLE_HEIGHT + C.CABINET_WALL
        writer.set_object(
            np.array(
                [
                    center[0] + rng.uniform(-C.CLOSE_SCATTER, C.CLOSE_SCATTER),
                    center[1] + rng.uniform(-C.CLOSE_SCATTER, C.CLOSE_SCATTER),
                    floor + C.OBJECT_HALF,
                ]
            ),
            np.array([1.0, 0.0, 0.0, 0.0]),
        )
        pose = post_place_pose(center)
        pose[:3] += rng.uniform(-C.CLOSE_SCATTER, C.CLOSE_SCATTER, size=3)
        writer.place_arm(pose[:3], pose[3:], home="forward")
        writer.set_fingers(1.0)

    def ee_goal(self, scene: Scene, data: mujoco.MjData) -> np.ndarray:
        cx, cy = C.CABINET_CENTERS_XY[self.cabinet]
        front = cx - C.CABINET_SIZE[0] / 2 - C.CABINET_WALL
        return np.concatenate([[front, cy, C.TABLE_HEIGHT + C.CABINET_SIZE[2] / 2], QUAT_FORWARD])

    def condition(self, scene: Scene, data: mujoco.MjData) -> tuple[bool, dict[str, float]]:
        opening = float(data.qpos[scene.door_qpos[self.cabinet]])
        # the hand's distance to the goal door's centre: did a failed episode ever get there?
        door = data.geom_xpos[scene.door_geoms[self.cabinet]]
        reach = float(np.linalg.norm(scene.ee_pos(data) - door))
        return opening < CLOSED_TOLERANCE, {"door_opening": opening, "door_distance": reach}
