"""Reach: bring the end effector to a random goal pose of fixed orientation (gripper down)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import mujoco
import numpy as np

from morphgym import constants as C
from morphgym.spatial import QUAT_DOWN, down_quat, quat_angle
from morphgym.tasks.base import Task

if TYPE_CHECKING:
    from morphgym.scene import Scene
    from morphgym.writer import SceneWriter

POSITION_TOLERANCE = 0.03  # [m]
ANGLE_TOLERANCE = np.deg2rad(10.0)  # [rad]
JOINT_NOISE = 0.3  # half-width of the random joint offsets around the drawn start pose [rad]


def _workspace_point(rng: np.random.Generator) -> np.ndarray:
    return np.array(
        [rng.uniform(*C.REACH_GOAL_X), rng.uniform(*C.REACH_GOAL_Y), rng.uniform(*C.REACH_GOAL_Z)]
    )


class ReachTask(Task):
    """Initial state: random arm joints — IK to a random start pose in the reach workspace, plus
    ±0.3 rad of joint noise, collision-free with the ee above the table — and a random goal in the
    workspace ``REACH_GOAL_{X,Y,Z}``, always pointing down. Success: ee within 3 cm and 10°
    of the goal for more than 20 steps."""

    name = "reach"
    index = 0
    hold_steps = 20

    def setup(self, writer: SceneWriter, rng: np.random.Generator) -> None:
        position = _workspace_point(rng)
        self.goal_pose = np.concatenate([position, QUAT_DOWN])
        scene, data = writer.scene, writer.data
        data.mocap_pos[scene.goal_mocap] = position
        data.mocap_quat[scene.goal_mocap] = QUAT_DOWN
        start = _workspace_point(rng)
        hand_yaw = rng.uniform(-C.REACH_START_YAW, C.REACH_START_YAW)
        writer.place_arm(start, down_quat(hand_yaw), home="down")
        writer.perturb_arm(rng, JOINT_NOISE)

    def goal_observation(self) -> np.ndarray:
        return self.goal_pose.astype(np.float32)

    def condition(self, scene: Scene, data: mujoco.MjData) -> tuple[bool, dict[str, float]]:
        dist = float(np.linalg.norm(scene.ee_pos(data) - self.goal_pose[:3]))
        angle = quat_angle(scene.ee_quat(data), self.goal_pose[3:])
        ok = dist < POSITION_TOLERANCE and angle < ANGLE_TOLERANCE
        return ok, {"goal_distance": dist, "goal_angle": angle}
