"""The surrogate on the warp backend: many designs × episodes scored in one batch of worlds.

:func:`evaluate_designs` runs every (design, episode) pair of its designs as one world of a
``morphgym.warp.BatchedMorphEnv``: episode k of every design starts from seed ``seed + k``, as on
the C backend (the same goal, object and doors; a paired comparison across designs and across
backends), and the policy acts on all worlds' observations in one call a step. ``evaluate(...,
backend="warp")`` is the one-design case. π_R should be trained on data of the same backend
(its images come from the warp ray caster there, docs/warp.md). Designs that move the camera (since
2026-12-21) run here too, each world from its own mount.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from morphgym.constants import MAX_EPISODE_STEPS
from morphgym.morphology import MorphLike, Morphology
from optimize.design_space import needs_camera
from optimize.evaluate import (
    EvalConfig,
    EvalResult,
    EvaluationError,
    _policy_argument,
    image_size_for,
    result_design,
)


def _acting(policy: Any, cfg: EvalConfig) -> Any:
    if isinstance(policy, str):
        from prism import load_acting

        return load_acting(policy, precision=cfg.precision, weights=cfg.weights)
    return policy


def evaluate_designs(
    policy: Any,
    morphs: Sequence[MorphLike | None],
    task: str,
    config: EvalConfig,
    device: str | None = None,
) -> list[EvalResult]:
    """One :class:`EvalResult` per design, all designs' episodes in one batch of worlds.

    Args:
        policy: as :func:`optimize.evaluate.evaluate`'s (a path, a loaded policy, or None with
            ``mode="expert"``).
        morphs: the designs (``None`` is the human design).
        task: the task.
        config: the episodes, the first seed, the mode, the image size, the chunk execution.
        device: the warp device (``None``: warp's default).
    """
    from morphgym.warp import BatchedMorphEnv

    if (policy is None) != (config.mode == "expert"):
        raise EvaluationError(
            "give a policy for modes 'onboard'/'privileged' and none for 'expert'"
        )
    if not morphs:
        raise EvaluationError("evaluate_designs needs at least one design")
    designs = [Morphology.human() if m is None else Morphology.from_any(m) for m in morphs]
    episodes = config.episodes_for(task)
    acting = None if policy is None else _acting(_policy_argument(policy, config), config)
    worlds = [(d, k) for d in range(len(designs)) for k in range(episodes)]
    n = len(worlds)
    env = BatchedMorphEnv(
        task,
        n,
        morph=[designs[d] for d, _ in worlds],
        image_size=image_size_for(config.image_size, acting),
        device=device,
        rotation_action="delta" if acting is None else acting.rotation_action,
        autoreset=False,
        # The morph observation holds the mount where a design moved it or the policy reads it.
        camera_design=any(needs_camera(d, acting) for d in designs),
    )
    obs, _ = env.reset(seed=[config.seed + k for _, k in worlds])
    if acting is None:
        import morphgym

        experts = [morphgym.make_expert(h) for h in env.hosts]
        for expert in experts:
            expert.reset()
        follower = None
    else:
        from prism import ChunkFollower

        follower = ChunkFollower(acting, n, config.chunk_execute, config.chunk_m)
    live = np.ones(n, dtype=bool)
    steps = np.zeros(n, dtype=np.int64)
    success = np.zeros(n, dtype=bool)
    final: list[dict[str, float]] = [{} for _ in range(n)]
    smallest: list[dict[str, float]] = [{} for _ in range(n)]
    for _ in range(MAX_EPISODE_STEPS):
        if follower is not None:
            actions = follower.act(obs, list(range(n)), mode=config.mode)  # type: ignore[arg-type]  # not expert here
        else:
            actions = np.stack([x.act() for x in experts])
        obs, _, terminated, truncated, info = env.step(actions)
        for w in map(int, np.flatnonzero(live)):
            steps[w] += 1
            terms = {k: float(v) for k, v in info["terms"][w].items()}
            final[w] = terms
            for key, value in terms.items():
                smallest[w][key] = min(value, smallest[w].get(key, value))
            if terminated[w] or truncated[w]:
                success[w], live[w] = bool(terminated[w]), False
        if not live.any():
            break
    env.close()
    results = []
    for d, design in enumerate(designs):
        rows = [w for w, (dd, _) in enumerate(worlds) if dd == d]
        results.append(
            EvalResult(
                task=task,
                morph=result_design(design),
                mode=config.mode,
                seeds=tuple(config.seed + worlds[w][1] for w in rows),
                successes=tuple(bool(success[w]) for w in rows),
                steps=tuple(int(steps[w]) for w in rows),
                final=tuple(final[w] for w in rows),
                smallest=tuple(smallest[w] for w in rows),
            )
        )
    return results
