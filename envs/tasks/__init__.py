"""The four sub-tasks of the paper, by name.

What lives here (each task's ``name`` and ``index``, as in ``morphgym.task_table.TASK_TABLE``):

- ``base``: ``Task``, the interface: a sub-task's initial state, targets and success criterion.
- ``reach``: ``ReachTask`` (``"reach"``, 0): the end effector to a random goal pose, gripper down.
- ``pick``: ``PickTask`` (``"pick"``, 1): lift the object 20 cm off the table.
- ``place``: ``PlaceTask`` (``"place"``, 2): release the held object inside the open cabinet.
- ``close``: ``CloseTask`` (``"close"``, 3): retract from the cabinet and push its door shut.
"""

from __future__ import annotations

from morphgym.tasks.base import Task
from morphgym.tasks.close import CloseTask
from morphgym.tasks.pick import PickTask
from morphgym.tasks.place import PlaceTask
from morphgym.tasks.reach import ReachTask

__all__ = ["CloseTask", "PickTask", "PlaceTask", "ReachTask", "Task"]
