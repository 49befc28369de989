"""Write small synthetic datasets that follow `docs/dataset.md` exactly (test and benchmark only).

The data are learnable: the action is a function of the object position, which the privileged state
holds directly and the image shows as a bright square, so both encoders can predict it.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Sequence
from pathlib import Path

import h5py
import numpy as np

from prism.schema import PRIVILEGED_SIZES, TASKS

# The schema's own table and task order (prism.schema); tests/envs/test_task_table.py holds it equal
# to morphgym's and to the table of docs/dataset.md.
PRIVILEGED_WIDTHS = PRIVILEGED_SIZES
MORPH_LOW = np.array([-0.3, 0.0, -0.05, -0.05, -0.2, 0.0, -0.05])
MORPH_HIGH = np.array([0.3, 0.3, 0.4, 0.3, 0.3, 0.2, 0.2])


def synthetic_episode(
    rng: np.random.Generator,
    steps: int,
    image_size: int,
    task: str,
    morph: np.ndarray,
    noise: int = 0,
) -> dict[str, np.ndarray]:
    """One episode's arrays, keyed by their path inside the episode group.

    `noise` > 0 adds a uniform per-pixel texture of that amplitude, so the images compress about as
    badly as rendered ones (for benchmarks).
    """
    obj = rng.uniform(-1.0, 1.0, size=(steps, 3)).astype(np.float32)  # (T, 3)
    images = np.full((steps, image_size, image_size, 3), 40, dtype=np.uint8)
    if noise:
        images += rng.integers(0, noise, size=images.shape, dtype=np.uint8)
    side = max(2, image_size // 6)
    rows = ((obj[:, 1] + 1) / 2 * (image_size - side)).astype(int)
    cols = ((obj[:, 0] + 1) / 2 * (image_size - side)).astype(int)
    for t in range(steps):
        images[t, rows[t] : rows[t] + side, cols[t] : cols[t] + side] = int(130 + 120 * obj[t, 2])
    angle = 0.5 * obj[:, 0]  # rotation about z [rad]
    actions = np.zeros((steps, 8), dtype=np.float32)
    actions[:, 0:3] = 0.05 * obj
    actions[:, 3] = np.cos(angle / 2)
    actions[:, 6] = np.sin(angle / 2)
    actions[:, 7] = (obj[:, 2] > 0).astype(np.float32)
    privileged = {
        k: rng.normal(0.0, 0.1, size=(steps, w)).astype(np.float32)
        for k, w in PRIVILEGED_WIDTHS.items()
    }
    privileged["object"][:, 0:3] = obj
    privileged["object"][:, 3:7] = [1.0, 0.0, 0.0, 0.0]
    goal = np.zeros((steps, 7), dtype=np.float32)
    if task == "reach":
        goal[:] = rng.uniform(-0.5, 0.5, size=7)
    one_hot = np.zeros((steps, 4), dtype=np.float32)
    one_hot[:, TASKS.index(task)] = 1.0
    arrays = {
        "obs/image": images,
        "obs/goal": goal,
        "obs/task": one_hot,
        "obs/morph": np.broadcast_to(morph.astype(np.float32), (steps, 7)).copy(),
        "actions": actions,
        "qpos": rng.normal(size=(steps, 16)),
        "qvel": rng.normal(size=(steps, 15)),
    }
    arrays.update({f"obs/privileged/{k}": v for k, v in privileged.items()})
    return arrays


def write_shard(
    path: str | Path,
    num_episodes: int = 4,
    steps: int | Sequence[int] = 10,
    image_size: int = 32,
    seed: int = 0,
    task: str | None = None,
    morph: Sequence[float] | None = None,
    first_episode_seed: int = 0,
    noise: int = 0,
) -> Path:
    """Write one shard (atomically: tmp file, then rename) and return its path.

    Args:
        path: the `.hdf5` file to write.
        num_episodes: number of `demo_<k>` groups.
        steps: T of every episode, or one T per episode.
        image_size: H = W [px].
        seed: seed of the content generator.
        task: the task of every episode; `None` cycles through the four tasks.
        morph: a fixed design (7 deltas [m]); `None` samples one per episode.
        first_episode_seed: `seed` attribute of the first episode (unique within a dataset).
        noise: amplitude of a per-pixel image texture (0 = flat images that compress well).
    """
    path = Path(path)
    rng = np.random.default_rng(seed)
    lengths = [steps] * num_episodes if isinstance(steps, int) else list(steps)
    tmp = path.with_name(path.name + ".tmp")
    with h5py.File(tmp, "w") as f:
        f.attrs["format"] = "morphgym-dataset"
        f.attrs["format_version"] = 2
        f.attrs["env_id"] = "MorphPick-v0"
        f.attrs["image_size"] = image_size
        data = f.create_group("data")
        for k, length in enumerate(lengths):
            ep_task = task if task is not None else TASKS[k % len(TASKS)]
            ep_morph = (
                np.asarray(morph, dtype=np.float64)
                if morph is not None
                else rng.uniform(MORPH_LOW, MORPH_HIGH)
            )
            group = data.create_group(f"demo_{k}")
            for name, array in synthetic_episode(
                rng, length, image_size, ep_task, ep_morph, noise
            ).items():
                if name == "obs/image":
                    group.create_dataset(
                        name, data=array, chunks=(1, image_size, image_size, 3), compression="gzip"
                    )
                else:
                    group.create_dataset(name, data=array)
            group.attrs["task"] = ep_task
            group.attrs["morph"] = ep_morph
            group.attrs["seed"] = first_episode_seed + k
            group.attrs["success"] = True
            group.attrs["num_steps"] = length
            group.attrs["mjcf_sha1"] = hashlib.sha1(ep_morph.tobytes()).hexdigest()
    os.replace(tmp, path)
    return path


def random_observation(batch: int | None = None, image_size: int = 32, seed: int = 0) -> dict:
    """An observation dict as the env returns it; `batch` adds a leading axis of that size."""
    rng = np.random.default_rng(seed)
    lead = () if batch is None else (batch,)
    return {
        "image": rng.integers(0, 255, size=(*lead, image_size, image_size, 3), dtype=np.uint8),
        "goal": rng.normal(size=(*lead, 7)).astype(np.float32),
        "task": np.broadcast_to(np.eye(4, dtype=np.float32)[1], (*lead, 4)),
        "morph": rng.uniform(MORPH_LOW, MORPH_HIGH, size=(*lead, 7)).astype(np.float32),
        "privileged": {
            k: rng.normal(size=(*lead, w)).astype(np.float32) for k, w in PRIVILEGED_WIDTHS.items()
        },
    }
