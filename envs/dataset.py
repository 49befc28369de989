"""The dataset writer: one HDF5 shard per work unit, written atomically (schema: docs/dataset.md)."""

from __future__ import annotations

import json
import os
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import h5py
import numpy as np

# FORMAT and FORMAT_VERSION stay importable from here, where they lived before morphgym.schema.
from morphgym.schema import FORMAT, FORMAT_VERSION, PRIVILEGED_KEYS

SHARD_PREFIX = "shard-"
SHARD_SUFFIX = ".hdf5"
#: How an episode was made (episode attribute ``source``).
SOURCES = ("expert", "expert+noise", "policy+expert-labels", "expert-perturbed")


class Episode:
    """The steps of one episode, as recorded before each action."""

    def __init__(self, task: str, seed: int, morph: np.ndarray, mjcf_sha1: str) -> None:
        self.task, self.seed, self.morph, self.mjcf_sha1 = task, seed, morph, mjcf_sha1
        self.images: list[np.ndarray] = []
        self.goal: list[np.ndarray] = []
        self.task_onehot: list[np.ndarray] = []
        self.morph_obs: list[np.ndarray] = []
        self.privileged: dict[str, list[np.ndarray]] = {k: [] for k in PRIVILEGED_KEYS}
        self.actions: list[np.ndarray] = []
        self.qpos: list[np.ndarray] = []
        self.qvel: list[np.ndarray] = []
        self.executed: list[np.ndarray] = []
        #: the observation after the last action (``obs_final``, format 3); None where the
        #: episode is no trajectory (``magic perturb``'s unrelated states)
        self.final: dict[str, Any] | None = None
        self.success = False
        self.source = "expert"  # how the episode was made: SOURCES

    def add(
        self,
        obs: dict[str, Any],
        action: np.ndarray,
        qpos: np.ndarray,
        qvel: np.ndarray,
        executed: np.ndarray | None = None,
    ) -> None:
        """One step: the observation before the action, the action (the label), the state, and
        the action the env executed when it differs from the label (DART, policy rollouts)."""
        self.images.append(obs["image"])
        self.goal.append(obs["goal"])
        self.task_onehot.append(obs["task"])
        self.morph_obs.append(obs["morph"])
        for k in PRIVILEGED_KEYS:
            self.privileged[k].append(obs["privileged"][k])
        self.actions.append(np.asarray(action, dtype=np.float32))
        self.qpos.append(qpos.copy())
        self.qvel.append(qvel.copy())
        if executed is not None:
            self.executed.append(np.asarray(executed, dtype=np.float32))

    def __len__(self) -> int:
        return len(self.actions)


def shard_name(unit: int) -> str:
    return f"{SHARD_PREFIX}{unit:05d}{SHARD_SUFFIX}"


def write_shard(
    path: Path, episodes: Sequence[Episode], attrs: dict[str, Any], env_id: str, image_size: int
) -> None:
    """Writes ``episodes`` to ``path`` atomically: a temporary file renamed once complete.

    ``attrs`` go to the file's root as JSON strings (dicts, lists) or scalars.
    """
    tmp = path.with_name(path.name + ".tmp")
    with h5py.File(tmp, "w") as f:
        f.attrs["format"] = FORMAT
        f.attrs["format_version"] = FORMAT_VERSION
        f.attrs["env_id"] = env_id
        f.attrs["image_size"] = image_size
        for key, value in attrs.items():
            f.attrs[key] = json.dumps(value) if isinstance(value, (dict, list)) else value
        data = f.create_group("data")
        for i, ep in enumerate(episodes):
            g = data.create_group(f"demo_{i}")
            steps = {
                "image": np.stack(ep.images),  # (T, H, W, 3) uint8
                "goal": np.stack(ep.goal),
                "task": np.stack(ep.task_onehot),
                "morph": np.stack(ep.morph_obs),
                "privileged": {k: np.stack(ep.privileged[k]) for k in PRIVILEGED_KEYS},
            }
            _write_observation(g, "obs", steps)
            if ep.final is not None:  # one step in the layout of obs: (1, …)
                _write_observation(g, "obs_final", _one_step(ep.final))
            g.create_dataset("actions", data=np.stack(ep.actions).astype(np.float32))
            g.create_dataset("qpos", data=np.stack(ep.qpos).astype(np.float64))
            g.create_dataset("qvel", data=np.stack(ep.qvel).astype(np.float64))
            if ep.executed:
                g.create_dataset("executed_actions", data=np.stack(ep.executed))
            g.attrs["task"] = ep.task
            g.attrs["morph"] = np.asarray(ep.morph, dtype=np.float64)
            g.attrs["seed"] = int(ep.seed)
            g.attrs["success"] = bool(ep.success)
            g.attrs["num_steps"] = len(ep)
            g.attrs["mjcf_sha1"] = ep.mjcf_sha1
            g.attrs["source"] = ep.source
    os.replace(tmp, path)


_PARTS = ("image", "goal", "task", "morph")  # the observation's entries besides privileged


def _one_step(obs: dict[str, Any]) -> dict[str, Any]:
    """An observation as a stack of one step: each entry (1, …)."""
    out: dict[str, Any] = {key: np.asarray(obs[key])[None] for key in _PARTS}
    out["privileged"] = {k: np.asarray(obs["privileged"][k])[None] for k in PRIVILEGED_KEYS}
    return out


def _write_observation(g: h5py.Group, prefix: str, obs: dict[str, Any]) -> None:
    """Observations (a leading axis over steps) as ``prefix/image``, ``prefix/goal``, …: images
    one frame per gzip chunk, the low-dimensional parts float32."""
    images = np.asarray(obs["image"], dtype=np.uint8)
    g.create_dataset(
        f"{prefix}/image",
        data=images,
        chunks=(1, *images.shape[1:]),
        compression="gzip",
        compression_opts=1,
        shuffle=True,
    )
    for key in _PARTS[1:]:
        g.create_dataset(f"{prefix}/{key}", data=np.asarray(obs[key], dtype=np.float32))
    for k in PRIVILEGED_KEYS:
        g.create_dataset(
            f"{prefix}/privileged/{k}", data=np.asarray(obs["privileged"][k], dtype=np.float32)
        )


def read_observations(group: h5py.Group, final: bool = False) -> dict[str, Any]:
    """An episode's observations as the env's observation dict, each entry with a leading axis
    over steps: the T observations before each action, or with ``final`` the T + 1 that add the
    one after the last action (``obs_final``, format 3).

    Raises:
        KeyError: ``final`` and the episode has no ``obs_final`` (format 2, or no trajectory).
    """
    prefixes = ("obs", "obs_final") if final else ("obs",)
    if final and "obs_final" not in group:
        raise KeyError(f"{group.name} has no obs_final (dataset format 2, or no trajectory)")

    def read(key: str) -> np.ndarray:
        return np.concatenate([group[f"{prefix}/{key}"][()] for prefix in prefixes])

    obs: dict[str, Any] = {key: read(key) for key in _PARTS}
    obs["privileged"] = {k: read(f"privileged/{k}") for k in PRIVILEGED_KEYS}
    return obs


def read_shard_attrs(path: Path) -> dict[str, Any]:
    """Root attributes of a shard, JSON strings decoded."""
    out: dict[str, Any] = {}
    with h5py.File(path, "r") as f:
        for key, value in f.attrs.items():
            if isinstance(value, str) and value[:1] in "[{":
                value = json.loads(value)
            out[key] = value.item() if isinstance(value, np.generic) else value
    return out


def shard_paths(folder: Path) -> list[Path]:
    """Complete shards of a dataset folder, in unit order."""
    return sorted(Path(folder).glob(f"{SHARD_PREFIX}*{SHARD_SUFFIX}"))


def episode_groups(folder: Path) -> Iterator[h5py.Group]:
    """Every episode (its HDF5 group ``data/demo_<k>``) of a dataset folder, in shard and episode
    order; a group's shard is open until the next group is drawn."""
    for path in shard_paths(folder):
        with h5py.File(path, "r") as f:
            for name in sorted(f["data"], key=lambda n: int(n.split("_")[1])):
                yield f["data"][name]


def episode_seeds(folder: Path) -> list[int]:
    """Seeds of every episode in a dataset folder, in shard and episode order."""
    return [int(g.attrs["seed"]) for g in episode_groups(folder)]


def keep_first(path: Path, count: int) -> None:
    """Rewrites a shard atomically keeping only its first ``count`` episodes."""
    tmp = path.with_name(path.name + ".tmp")
    with h5py.File(path, "r") as src, h5py.File(tmp, "w") as dst:
        for key, value in src.attrs.items():
            dst.attrs[key] = value
        dst.attrs["kept"] = count
        data = dst.create_group("data")
        for i in range(count):
            src.copy(src["data"][f"demo_{i}"], data, name=f"demo_{i}")
    os.replace(tmp, path)
