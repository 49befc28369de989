"""Scripted experts for the four tasks, and ``make_expert``.

What lives here:

- ``base``: ``Expert``: ``Waypoint``s through the env's own IK; ``FAILURE_REASONS`` of a missed one.
- ``reach``: ``ReachExpert``: straight to the goal pose, then stay.
- ``pick``: ``PickExpert``: approach above the cube, descend, close the fingers, lift.
- ``place``: ``PlaceExpert``: carry into the open cabinet, gripper horizontal; release, retract.
- ``close``: ``CloseExpert``: rise, pass over the open door, push it shut along its arc.

``make_expert`` (here) picks the one of an env's task from ``morphgym.task_table.EXPERTS``.
"""

from __future__ import annotations

import gymnasium as gym

from morphgym.errors import EnvConfigError
from morphgym.experts.base import (
    FAILURE_REASONS,
    ROTATION_SCHEDULES,
    Expert,
    ExpertResult,
    RotationSchedule,
    Waypoint,
)


def make_expert(
    env: gym.Env, rotation_schedule: RotationSchedule = "fast", insert_tol: float | None = None
) -> Expert:
    """The scripted expert for ``env``'s task (any wrapper of a ``MorphEnv``).

    Args:
        env: the env.
        rotation_schedule: ``fast`` turns the gripper at up to ``Expert.rotation_speed`` per step
            from the first step; ``slerp`` spreads the turn along the approach.
        insert_tol: place only: how near the insertion point the hand comes before it releases
            [m]; None: ``morphgym.experts.place.INSERT_TOL``.
    """
    from morphgym.task_table import EXPERTS

    task = getattr(env.unwrapped, "task_name", None)
    if task not in EXPERTS:
        raise EnvConfigError(
            f"no expert for {env!r}: expected a morphgym env, task one of {list(EXPERTS)}"
        )
    expert = EXPERTS[task](env, rotation_schedule)
    if insert_tol is not None:
        from morphgym.experts.place import check_insert_tol

        expert.insert_tol = check_insert_tol(insert_tol, task)
    return expert


__all__ = [
    "FAILURE_REASONS",
    "ROTATION_SCHEDULES",
    "Expert",
    "ExpertResult",
    "RotationSchedule",
    "Waypoint",
    "make_expert",
]
