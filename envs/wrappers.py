"""Wrappers that give morphgym's observation the shape RL libraries expect.

Stable-Baselines3's ``MultiInputPolicy`` takes a flat ``Dict`` of ``Box`` spaces, while a morphgym
observation nests the simulator's ground truth in a ``privileged`` ``Dict``.
:class:`FlatDictObservation` flattens it. Nothing here imports an RL library (morphgym never
imports torch; see tests/envs/test_layering.py).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, cast

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from morphgym.errors import EnvConfigError
from morphgym.schema import PRIVILEGED_KEYS

#: Name of the Box that concatenates the selected privileged entries.
STATE_KEY = "state"
_PRIVILEGED = "privileged"
_DEFAULT_KEYS = ("goal", "task", "morph")


def _selection(chosen: Sequence[str], valid: Sequence[str], what: str) -> list[str]:
    """``chosen`` checked against ``valid``, in ``valid``'s order; raises naming the bad key."""
    if isinstance(chosen, str):
        raise TypeError(f"{what} must be a sequence of key names, got the string {chosen!r}")
    for key in chosen:
        if key not in valid:
            raise EnvConfigError(f"unknown {what} key {key!r}; valid keys are {list(valid)}")
    repeated = sorted({key for key in chosen if list(chosen).count(key) > 1})
    if repeated:
        raise EnvConfigError(f"{what} key(s) {repeated} given more than once")
    return [key for key in valid if key in chosen]


class FlatDictObservation(
    gym.ObservationWrapper[dict[str, Any], np.ndarray, dict[str, Any]],
    gym.utils.RecordConstructorArgs,
):
    """A morphgym observation as a flat ``Dict`` of ``Box`` spaces (what SB3's ``MultiInputPolicy`` takes).

    Example::

        env = FlatDictObservation(gym.make("MorphReach-v0", image_size=32))
        env.observation_space  # Dict(goal: (7,), morph: (7,), state: (42,), task: (4,))

    **Keyword arguments**:

    - ``keys``: the top-level entries to keep, among ``image``, ``goal``, ``task`` and ``morph``
      (default ``("goal", "task", "morph")``). ``image`` stays the env's uint8 (S, S, 3) Box, which
      SB3 recognises as an image (it transposes it to channels-first and scales it itself).
    - ``privileged``: the privileged entries to keep (default ``None``: all of them; ``()``: none),
      among ``joints, ee, ee_goal, object, contact, cabinet, ee_cmd``.
    - ``split_privileged``: ``False`` (default) puts them into one float32 Box ``state``, the
      selected entries concatenated in the env's order whatever the order given (42 wide for all of
      them); ``True`` keeps one Box per entry, under the entry's own name.

    Unknown or repeated names raise :class:`~morphgym.EnvConfigError` naming the key and the valid
    ones. Action, reward, termination and ``info`` are the env's.
    """

    def __init__(
        self,
        env: gym.Env[dict[str, Any], np.ndarray],
        keys: Sequence[str] = _DEFAULT_KEYS,
        privileged: Sequence[str] | None = None,
        split_privileged: bool = False,
    ) -> None:
        gym.utils.RecordConstructorArgs.__init__(
            self, keys=keys, privileged=privileged, split_privileged=split_privileged
        )
        gym.ObservationWrapper.__init__(self, env)
        space = env.observation_space
        inner = space.get(_PRIVILEGED) if isinstance(space, spaces.Dict) else None
        if (
            not isinstance(space, spaces.Dict)
            or not isinstance(inner, spaces.Dict)
            or set(inner) != set(PRIVILEGED_KEYS)
            or not all(isinstance(box, spaces.Box) for box in inner.values())
        ):
            raise EnvConfigError(
                "FlatDictObservation needs a morphgym observation (a Dict whose 'privileged' Dict "
                f"holds the Boxes {list(PRIVILEGED_KEYS)}), got {space}"
            )
        top_level = [key for key in space if key != _PRIVILEGED]
        if _PRIVILEGED in keys:
            raise EnvConfigError(
                f"keys cannot hold 'privileged'; choose its entries with privileged= among "
                f"{list(PRIVILEGED_KEYS)} (valid keys are {top_level})"
            )
        self.keys = _selection(keys, top_level, "observation")
        # gymnasium's Dict sorts its keys; the state follows PRIVILEGED_KEYS, as prism and the datasets.
        self.privileged = _selection(
            PRIVILEGED_KEYS if privileged is None else privileged, PRIVILEGED_KEYS, _PRIVILEGED
        )
        self.split_privileged = bool(split_privileged)
        if not self.keys and not self.privileged:
            raise EnvConfigError("FlatDictObservation was given no key: keep at least one entry")

        flat: dict[str, spaces.Space[Any]] = {key: space[key] for key in self.keys}
        if self.split_privileged:
            flat.update({key: inner[key] for key in self.privileged})
        elif self.privileged:
            boxes = [cast(spaces.Box, inner[key]) for key in self.privileged]
            flat[STATE_KEY] = spaces.Box(
                np.concatenate([box.low for box in boxes]),  # (n,)
                np.concatenate([box.high for box in boxes]),
                dtype=np.float32,
            )
        self.observation_space = spaces.Dict(flat)

    def observation(self, observation: dict[str, Any]) -> dict[str, Any]:
        """The selected entries of one env observation, the privileged ones flattened."""
        nested = observation[_PRIVILEGED]
        flat = {key: observation[key] for key in self.keys}
        if self.split_privileged:
            flat.update({key: nested[key] for key in self.privileged})
        elif self.privileged:
            flat[STATE_KEY] = np.concatenate(
                [nested[key] for key in self.privileged], dtype=np.float32
            )
        return flat
