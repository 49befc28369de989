"""Pick expert: approach above the cube, descend, close the fingers, lift."""

from __future__ import annotations

import numpy as np

from morphgym.experts.base import STAY, Expert, Waypoint
from morphgym.spatial import down_quat, yaw_of_box

APPROACH_HEIGHT = 0.10  # above the cube's centre [m]
LIFT = 0.30  # final height of the grasp point above the cube's start [m]


class PickExpert(Expert):
    """Gripper down, aligned with the cube's nearest face pair; a lost grasp is ``grasp_slip``."""

    def make_plan(self) -> list[Waypoint]:
        pose = self.env.scene.object_pose(self.env.data)
        q = down_quat(yaw_of_box(pose[3:]))
        obj = pose[:3]
        up = np.array([0.0, 0.0, 1.0])
        return [
            Waypoint(obj + APPROACH_HEIGHT * up, q, 1.0, speed=0.03, tol=0.01, name="approach"),
            Waypoint(
                obj + 0.004 * up,
                q,
                1.0,
                speed=0.015,
                tol=0.006,
                angle_tol=0.06,
                timeout=40,
                name="descend",
            ),
            Waypoint(
                obj + 0.004 * up, q, 0.0, tol=0.03, angle_tol=0.3, hold=6, timeout=20, name="grasp"
            ),
            Waypoint(
                obj + LIFT * up, q, 0.0, speed=0.02, tol=0.03, angle_tol=0.3, hold=STAY, name="lift"
            ),
        ]

    def follow(self) -> None:
        if self._k <= 1:  # before the grasp the cube may have been pushed: aim where it lies
            self.plan = self.make_plan()
        elif self._k >= 3 and not self.env.scene.finger_contact(self.env.data):
            self.reset()  # lifting without the cube: open, approach it again where it lies

    def check_grasp(self) -> None:
        lifting = self._k >= 3
        if (
            lifting
            and self.result.failure is None
            and not self.env.scene.finger_contact(self.env.data)
        ):
            self.result.failure = "grasp_slip"
            self.result.failed_waypoint = "lift"
