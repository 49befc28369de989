"""Every env id, registered in one place with its time limit."""

from __future__ import annotations

import gymnasium as gym

from morphgym import constants as C

#: Env id by task name.
ENV_IDS: dict[str, str] = {
    "reach": "MorphReach-v0",
    "pick": "MorphPick-v0",
    "place": "MorphPlace-v0",
    "close": "MorphClose-v0",
}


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
