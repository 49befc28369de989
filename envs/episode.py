"""The one episode loop of every stage that steps one env: :func:`rollout`.

Collection, DAgger's rollouts, ``magic demo``, ``magic inspect`` and the report's replay all run
the same episode: ``env.reset(seed=seed)``, the expert's reset, then one ``act`` and one
``env.step`` a step until the env terminates or truncates (or ``max_steps`` cuts it). They differ
only in what they record, which they do in their callbacks: ``act`` runs at the state its action
is taken from (the label, qpos, a segmentation render), ``on_step`` at the state the step left (a
video frame). ``act`` is any callable, so a torch policy acts here without morphgym importing
torch. :func:`record_episode` is the loop with the dataset's recording (collection and DAgger).

The evaluator (``optimize.evaluate``) keeps its own loop: it steps several envs in lockstep for
one batched policy call a step (docs/architecture.md, "Episode loops").
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, cast

import gymnasium as gym
import numpy as np

from morphgym.dataset import Episode
from morphgym.mjcf import mjcf_sha1

if TYPE_CHECKING:
    from morphgym.env import MorphEnv
    from morphgym.experts import Expert

Obs = dict[str, Any]
#: observation → the action the env executes
Act = Callable[[Obs], np.ndarray]
#: observation → (label, executed): the action the dataset learns, and the one the env executes
#: (None: the label itself)
Label = Callable[[Obs], tuple[np.ndarray, np.ndarray | None]]


@dataclasses.dataclass(frozen=True)
class EpisodeResult:
    """How an episode ended.

    Attributes:
        steps: env steps taken.
        info: the last step's info (the reset's when no step was taken).
        terminated, truncated: the last step's flags; both False when ``max_steps`` ended it.
    """

    steps: int
    info: dict[str, Any]
    terminated: bool
    truncated: bool

    @property
    def success(self) -> bool:
        """The env's ``is_success`` at the end."""
        return bool(self.info.get("is_success", False))


def rollout(
    env: gym.Env,
    act: Act,
    seed: int,
    *,
    expert: Expert | None = None,
    on_reset: Callable[[Obs, dict[str, Any]], None] | None = None,
    on_step: Callable[[Obs, np.ndarray, float, dict[str, Any]], None] | None = None,
    max_steps: int | None = None,
) -> EpisodeResult:
    """One episode of ``env`` from ``env.reset(seed=seed)``, ``act`` choosing each action.

    Args:
        env: the env (any wrapper of a ``MorphEnv``).
        act: observation → action, called once a step before ``env.step`` while the simulator
            holds the state the observation shows, so a caller may record that state there.
        seed: the episode seed.
        expert: reset with the reset's observation and info before the first ``act``; ``act``
            may be its ``act`` or call it (a label).
        on_reset: called with the reset's observation and info (after the expert's reset).
        on_step: called after each step with its observation, the executed action, the reward
            and the info.
        max_steps: most steps; None: until the env terminates or truncates.
    """
    obs, info = env.reset(seed=seed)
    if expert is not None:
        expert.reset(obs, info)
    if on_reset is not None:
        on_reset(obs, info)
    steps, terminated, truncated = 0, False, False
    while max_steps is None or steps < max_steps:
        action = act(obs)
        obs, reward, terminated, truncated, info = env.step(action)
        steps += 1
        if on_step is not None:
            on_step(obs, action, float(reward), info)
        if terminated or truncated:
            break
    return EpisodeResult(steps, info, bool(terminated), bool(truncated))


def record_episode(
    env: gym.Env,
    label: Label,
    seed: int,
    *,
    expert: Expert | None = None,
    source: str = "expert",
    max_steps: int | None = None,
) -> tuple[Episode, EpisodeResult]:
    """One :func:`rollout` recorded as the dataset holds it (``morphgym.dataset.Episode``).

    Each step records the observation, ``label``'s label, qpos and qvel before the step, and the
    executed action where ``label`` gives one; the episode's ``final`` is the observation the last
    step returned (the reset's when no step was taken), so it holds T + 1 observations.

    Args:
        env, seed, expert, max_steps: :func:`rollout`'s.
        label: observation → (label, executed), executed None where the env executes the label
            (then the episode stores no executed actions).
        source: the episode's ``source`` (``morphgym.dataset.SOURCES``).
    """
    u = cast("MorphEnv", env.unwrapped)
    begun: list[Episode] = []  # at the reset, which draws the design of a random-design env

    def begin(obs: Obs, info: dict[str, Any]) -> None:
        begun.append(Episode(u.task_name, seed, u.design_vector, mjcf_sha1(u.morph, u.task_name)))
        begun[0].final = obs

    def act(obs: Obs) -> np.ndarray:
        action, executed = label(obs)
        begun[0].add(obs, action, u.data.qpos, u.data.qvel, executed)
        return action if executed is None else executed

    def after(obs: Obs, action: np.ndarray, reward: float, info: dict[str, Any]) -> None:
        begun[0].final = obs

    result = rollout(
        env, act, seed, expert=expert, on_reset=begin, on_step=after, max_steps=max_steps
    )
    episode = begun[0]
    episode.source = source
    episode.success = result.success
    return episode, result
