"""Every env id, registered in one place with its time limit."""

from __future__ import annotations

import gymnasium as gym

from morphgym import constants as C
from morphgym.task_table import TASK_TABLE

#: Env id by task name (from the task table).
ENV_IDS: dict[str, str] = {spec.name: spec.env_id for spec in TASK_TABLE}


def register_envs() -> None:
    """Registers the four envs with gymnasium (idempotent)."""
    for task, env_id in ENV_IDS.items():
        if env_id in gym.registry:
            continue
        gym.register(
            id=env_id,
            entry_point="morphgym.env:MorphEnv",
            kwargs={"task": task},
            max_episode_steps=C.MAX_EPISODE_STEPS,
        )
