"""Close expert: rise from the post-placing pose, pass over the open door, push it shut along its arc."""

from __future__ import annotations

import numpy as np

from morphgym import constants as C
from morphgym.experts.base import STAY, Expert, Waypoint
from morphgym.experts.place import cabinet_front
from morphgym.spatial import QUAT_FORWARD

PUSH_RADIUS = 0.85  # push point along the door, as a fraction of its width from the hinge
PUSH_HEIGHT = C.TABLE_HEIGHT + C.CABINET_SIZE[2] / 2  # [m]
OVER_HEIGHT = C.TABLE_HEIGHT + C.CABINET_SIZE[2] + 0.09  # passes over the open door [m]
ARC_STEP = 0.12  # door angle between push waypoints [rad]


def door_frame(index: int, angle: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Hinge (2,), unit vector along the door from the hinge (2,) and the door's outer normal (2,)
    in the world's xy plane, for cabinet ``index`` opened ``angle`` [rad]."""
    cy = C.CABINET_CENTERS_XY[index][1]
    sign = 1.0 if cy > 0 else -1.0  # the hinge is on the cabinet's outer edge
    hinge = np.array([cabinet_front(index) - C.CABINET_WALL / 2, cy + sign * C.CABINET_SIZE[1] / 2])
    along = np.array([-np.sin(angle), -sign * np.cos(angle)])
    normal = np.array([-np.cos(angle), sign * np.sin(angle)])
    return hinge, along, normal


class CloseExpert(Expert):
    """The push point follows the door's arc from its current opening to slightly past closed; the
    stand-off shrinks from the palm's half width (sideways push) to the fingertips (frontal push)."""

    def make_plan(self) -> list[Waypoint]:
        env = self.env
        cab = env.task.cabinet
        cy = C.CABINET_CENTERS_XY[cab][1]
        opening = float(env.data.qpos[env.scene.door_qpos[cab]])
        q = QUAT_FORWARD
        hinge, along, normal = door_frame(cab, opening)
        radius = PUSH_RADIUS * C.CABINET_SIZE[1]
        z = PUSH_HEIGHT
        start = hinge + radius * along + 0.08 * normal  # outside the open door, clear of it
        ee = env.scene.ee_pos(env.data)
        plan = [
            Waypoint(np.array([ee[0] - 0.02, cy, OVER_HEIGHT]), q, 0.0, tol=0.02, name="rise"),
            Waypoint(np.array([*start, OVER_HEIGHT]), q, 0.0, tol=0.02, name="over-door"),
            Waypoint(np.array([*start, z]), q, 0.0, tol=0.02, name="descend"),
        ]
        for angle in np.arange(opening, -0.08, -ARC_STEP):
            _, along, normal = door_frame(cab, angle)
            standoff = 0.02 + 0.05 * np.sin(max(angle, 0.0))
            xy = hinge + radius * along + standoff * normal
            plan.append(
                Waypoint(np.array([*xy, z]), q, 0.0, speed=0.02, tol=0.02, timeout=25, name="push")
            )
        plan[-1].hold = STAY
        return plan
