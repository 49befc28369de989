"""The task table: one row per sub-task of the paper, in the order of the one-hot ``task`` observation.

Every other list of tasks derives from :data:`TASK_TABLE`: ``morphgym.TASKS`` (``mjcf``), ``ENV_IDS``
(``registration``), ``TASK_CLASSES``, ``EXPERTS`` (both here),
``optimize.PAPER_EPISODES`` and ``optimize.search.TASK_GROUPS``. ``prism.schema.TASKS`` is the one
copy (prism may not import morphgym); a test holds it equal to this table's order.
"""

from __future__ import annotations

import dataclasses

from morphgym.errors import EnvConfigError
from morphgym.experts.base import Expert
from morphgym.experts.close import CloseExpert
from morphgym.experts.pick import PickExpert
from morphgym.experts.place import PlaceExpert
from morphgym.experts.reach import ReachExpert
from morphgym.tasks import CloseTask, PickTask, PlaceTask, ReachTask, Task


@dataclasses.dataclass(frozen=True)
class TaskSpec:
    """One sub-task: its name, where it sits in the one-hot, its env, its classes and its budget.

    Raises ``EnvConfigError`` if the task class names another task or sits at another index.
    """

    name: str  # the task's name: ``MorphEnv(task=...)``, dataset shards, CLI choices
    index: int  # its position in the one-hot ``task`` observation (and in TASKS)
    env_id: str  # the gymnasium id ``import morphgym`` registers
    task_class: type[Task]  # initial state and success criterion
    expert_class: type[Expert]  # the scripted expert that demonstrates it
    paper_episodes: int  # the paper's evaluation episodes per design
    instruction: str  # the task in words: a LeRobot export's task string (morphgym.export)

    def __post_init__(self) -> None:
        # The Task classes carry their own name and index (env.py reads them); they must agree.
        if (self.task_class.name, self.task_class.index) != (self.name, self.index):
            raise EnvConfigError(
                f"{self.task_class.__name__} is task {self.task_class.name!r} at index "
                f"{self.task_class.index}, but its row is {self.name!r} at index {self.index}"
            )


#: The four sub-tasks, row i at one-hot index i. Every other task list derives from this one.
TASK_TABLE: tuple[TaskSpec, ...] = (
    TaskSpec(
        "reach", 0, "MorphReach-v0", ReachTask, ReachExpert,
        paper_episodes=500, instruction="reach the goal pose",
    ),
    TaskSpec(
        "pick", 1, "MorphPick-v0", PickTask, PickExpert,
        paper_episodes=200, instruction="pick up the cube",
    ),
    TaskSpec(
        "place", 2, "MorphPlace-v0", PlaceTask, PlaceExpert,
        paper_episodes=200, instruction="place the cube in the open cabinet",
    ),
    TaskSpec(
        "close", 3, "MorphClose-v0", CloseTask, CloseExpert,
        paper_episodes=200, instruction="close the cabinet door",
    ),
)  # fmt: skip
if [spec.index for spec in TASK_TABLE] != list(range(len(TASK_TABLE))):
    raise EnvConfigError(
        f"task indices {[s.index for s in TASK_TABLE]} are not the rows' positions"
    )

#: Task class by task name.
TASK_CLASSES: dict[str, type[Task]] = {spec.name: spec.task_class for spec in TASK_TABLE}
#: Expert class by task name.
EXPERTS: dict[str, type[Expert]] = {spec.name: spec.expert_class for spec in TASK_TABLE}
