"""``make_vec``: a Gymnasium vector env in which every sub-env has its own design."""

from __future__ import annotations

import functools
from collections.abc import Sequence
from typing import Any

import gymnasium as gym

from morphgym.errors import EnvConfigError
from morphgym.morphology import MorphLike, Morphology
from morphgym.registration import ENV_IDS


def make_vec(
    env_id: str,
    morphs: Sequence[MorphLike | str],
    vectorization_mode: str = "sync",
    **kwargs: Any,
) -> gym.vector.VectorEnv:
    """One sub-env per entry of ``morphs`` (a design, or ``"random"``), stepped together.

    Args:
        env_id: a morphgym id, e.g. ``"MorphReach-v0"``.
        morphs: the design of each sub-env (anything ``Morphology.from_any`` takes, or "random").
        vectorization_mode: ``"sync"`` (one process) or ``"async"`` (a process per sub-env, started
            with ``spawn``, which works whatever GL state the parent holds; ``fork``, gymnasium's
            default, works too, as ``import morphgym`` turns llvmpipe's threads off, see
            :mod:`morphgym.rendering`).
        **kwargs: passed to every ``gymnasium.make`` (``image_size``, ``render_mode``).
    """
    if env_id not in ENV_IDS.values():
        raise EnvConfigError(f"unknown env id {env_id!r}; valid ids are {sorted(ENV_IDS.values())}")
    if not morphs:
        raise EnvConfigError("make_vec needs at least one design in morphs")
    designs = [
        m if isinstance(m, str) and m == "random" else Morphology.from_any(m) for m in morphs
    ]
    fns = [functools.partial(gym.make, env_id, morph=m, **kwargs) for m in designs]
    if vectorization_mode == "sync":
        return gym.vector.SyncVectorEnv(fns)
    if vectorization_mode == "async":
        return gym.vector.AsyncVectorEnv(fns, context="spawn")
    raise EnvConfigError(f"vectorization_mode {vectorization_mode!r} is not 'sync' or 'async'")
