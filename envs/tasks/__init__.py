"""The four sub-tasks of the paper, by name."""

from __future__ import annotations

from morphgym.tasks.base import Task
from morphgym.tasks.close import CloseTask
from morphgym.tasks.pick import PickTask
from morphgym.tasks.place import PlaceTask
from morphgym.tasks.reach import ReachTask

__all__ = ["CloseTask", "PickTask", "PlaceTask", "ReachTask", "Task"]
