"""The task interface: initial state, targets and the success criterion of one sub-task."""

from __future__ import annotations

import abc
from typing import TYPE_CHECKING, ClassVar

import mujoco
import numpy as np

if TYPE_CHECKING:
    from morphgym.scene import Scene
    from morphgym.writer import SceneWriter


class Task(abc.ABC):
    """One sub-task of the paper. Subclasses set up the episode and judge success.

    ``hold_steps``: success needs the condition to hold for *more than* this many consecutive steps
    (the paper's "for more than 20 time steps"); 0 means the first step it holds.
    """

    name: ClassVar[str]
    index: ClassVar[int]
    hold_steps: ClassVar[int] = 0

    def __init__(self) -> None:
        self.goal_pose = np.zeros(7)  # the task's target ee pose: xyz [m], quat wxyz
        self.cabinet = 0  # index of the goal cabinet (place, close)
        self._held = 0

    def reset(self, writer: SceneWriter, rng: np.random.Generator) -> None:
        """Sets the initial state in ``writer.data`` (qpos, goal) for a new episode."""
        self._held = 0
        self.setup(writer, rng)

    @abc.abstractmethod
    def setup(self, writer: SceneWriter, rng: np.random.Generator) -> None:
        """Draws and writes the initial state; called by :meth:`reset`."""

    @abc.abstractmethod
    def condition(self, scene: Scene, data: mujoco.MjData) -> tuple[bool, dict[str, float]]:
        """Whether the success condition holds now, and the named terms it was judged on."""

    def ee_goal(self, scene: Scene, data: mujoco.MjData) -> np.ndarray:
        """(7,) the task's target ee pose (privileged ``ee_goal``): xyz [m], quat wxyz."""
        return self.goal_pose.copy()

    def goal_observation(self) -> np.ndarray:
        """The ``goal`` entry of the observation: the goal pose for reach, zeros otherwise."""
        return np.zeros(7, dtype=np.float32)

    def update(self, scene: Scene, data: mujoco.MjData) -> tuple[bool, dict[str, float]]:
        """Counts the steps the condition has held; returns (success, terms)."""
        holds, terms = self.condition(scene, data)
        self._held = self._held + 1 if holds else 0
        terms["held_steps"] = float(self._held)
        return self._held > self.hold_steps, terms
