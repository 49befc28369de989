"""Pick: lift the object 20 cm off the table."""

from __future__ import annotations

from typing import TYPE_CHECKING

import mujoco
import numpy as np

from morphgym import constants as C
from morphgym.spatial import down_quat, yaw_of_box, yaw_quat
from morphgym.tasks.base import Task

if TYPE_CHECKING:
    from morphgym.scene import Scene
    from morphgym.writer import SceneWriter

LIFT_HEIGHT = 0.20  # how far the object's bottom must rise above the table [m]


class PickTask(Task):
    """Initial state: the cube at a random table position and yaw; the arm near it, gripper open and
    pointing down 8–15 cm above it. Success: the cube's bottom more than 20 cm above the table for
    more than 20 steps. ``ee_goal``: the grasp pose (the cube's centre, gripper down, aligned)."""

    name = "pick"
    index = 1
    hold_steps = 20

    def setup(self, writer: SceneWriter, rng: np.random.Generator) -> None:
        xy = np.array([rng.uniform(*C.OBJECT_X), rng.uniform(*C.OBJECT_Y)])
        yaw = rng.uniform(-C.PICK_OBJECT_YAW, C.PICK_OBJECT_YAW)
        writer.set_object(np.array([*xy, C.TABLE_HEIGHT + C.OBJECT_HALF]), yaw_quat(yaw))
        offset = rng.uniform(-C.PICK_HOVER_XY, C.PICK_HOVER_XY, size=2)
        above = np.array([*(xy + offset), C.TABLE_HEIGHT + rng.uniform(*C.PICK_HOVER_HEIGHT)])
        hand_yaw = rng.uniform(-C.PICK_START_YAW, C.PICK_START_YAW)
        writer.place_arm(above, down_quat(hand_yaw), home="down")
        writer.set_fingers(1.0)

    def ee_goal(self, scene: Scene, data: mujoco.MjData) -> np.ndarray:
        pose = scene.object_pose(data)
        return np.concatenate([pose[:3], down_quat(yaw_of_box(pose[3:]))])

    def condition(self, scene: Scene, data: mujoco.MjData) -> tuple[bool, dict[str, float]]:
        obj = scene.object_pose(data)[:3]
        lift = float(obj[2] - C.OBJECT_HALF - C.TABLE_HEIGHT)
        # the hand's distance to the cube says whether a failed episode ever reached it
        reach = float(np.linalg.norm(scene.ee_pos(data) - obj))
        return lift > LIFT_HEIGHT, {"object_lift": lift, "grasp_distance": reach}
