"""Reach expert: straight to the goal pose, then stay."""

from __future__ import annotations

from morphgym.experts.base import STAY, Expert, Waypoint


class ReachExpert(Expert):
    """One waypoint, the goal pose; the ee stays there for the 20-step success window."""

    def make_plan(self) -> list[Waypoint]:
        goal = self.env.task.goal_pose
        return [
            Waypoint(
                goal[:3],
                goal[3:],
                finger=1.0,
                tol=0.008,
                angle_tol=0.05,
                hold=STAY,
                timeout=120,
                name="goal",
            )
        ]
