"""Reading the demonstration dataset (`docs/dataset.md`) for training.

`PrismDataset` gives random access to every step of every episode of any number of HDF5 shards.
The low-dimensional arrays (272 bytes a step) are read into memory once, when the dataset is
built: the statistics need them anyway, and a batch of them is then one fancy-indexing gather.
Images stay on disk and are read per sample from files each DataLoader worker opens lazily for
itself (`cache_images=True` loads them into memory too, for small sets). The shapes are checked
first, from the files' metadata, so a dataset that would not fit into memory is refused, naming
the bytes, before anything is read (`memory_needed`, `available_memory`).

Indexing with an int gives one sample, with a sequence of ints a whole batch: the `Trainer` hands a
`StepBatchSampler` to a `DataLoader` with `batch_size=None`, so a worker builds a batch in one call.
With `action_chunk` = k > 1 a sample also carries the actions of its episode's next k − 1 steps,
gathered at batch time from the same in-memory arrays (`PrismDataset.chunk_rows`).
"""

from __future__ import annotations

import contextlib
import copy
import itertools
import os
import re
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import torch

from prism.distributed import Distributed
from prism.errors import ConfigError, DatasetError
from prism.schema import (
    ACTION_DIM,
    ACTION_QUAT,
    ACTION_XYZ,
    DATASET_FORMAT,
    DATASET_FORMAT_VERSIONS,
    LOWDIM_WIDTHS,
    MORPH_DIM,
    MORPH_DIMS,
    PRIVILEGED_SIZES,
    privileged_columns,
)
from prism.stats import Statistics

#: Columns of the flat privileged vector holding the `ee_goal` orientation (quat wxyz).
EE_GOAL_QUAT = privileged_columns(("ee_goal",))[3:7]

Batch = dict[str, np.ndarray]
"""Arrays by key: `image` (…, H, W, 3) uint8 and `goal`, `task`, `morph`, `privileged`, `action`
(…, width) float32, with a leading batch axis B for a batch; with `action_chunk` = k > 1 also
`action_chunk` (…, k, 8) (the actions of steps t … t + k − 1), `action_chunk_mask` (…, k) float32
(1 where that label is the demonstration's continuation) and `action_chunk_ee_goal_quat`
(…, k, 4), the raw privileged `ee_goal` orientation of those steps (`with_target_rotation`)."""

_EPISODE = re.compile(r"^demo_(\d+)$")
_WIDTHS = {**LOWDIM_WIDTHS, "action": ACTION_DIM}
#: Each in-memory array's HDF5 datasets with their widths, in the order of its columns.
_LOWDIM_PARTS: dict[str, list[tuple[str, int]]] = {
    "goal": [("obs/goal", LOWDIM_WIDTHS["goal"])],
    "task": [("obs/task", LOWDIM_WIDTHS["task"])],
    "morph": [("obs/morph", LOWDIM_WIDTHS["morph"])],
    "privileged": [(f"obs/privileged/{key}", w) for key, w in PRIVILEGED_SIZES.items()],
    "action": [("actions", ACTION_DIM)],
}


def _parts(morph_width: int) -> dict[str, list[tuple[str, int]]]:
    """`_LOWDIM_PARTS` for a dataset whose morph has `morph_width` columns."""
    return {**_LOWDIM_PARTS, "morph": [("obs/morph", morph_width)]}


def _morph_width(group: h5py.Group, where: str) -> int:
    """The width of an episode's `obs/morph` (7 links, or 10 with the camera mount)."""
    if "obs/morph" not in group or len(group["obs/morph"].shape) != 2:
        return MORPH_DIM  # the schema check reports what is wrong
    width = int(group["obs/morph"].shape[1])
    if width not in MORPH_DIMS:
        raise DatasetError(
            f"{where}: morph has {width} columns, expected one of {list(MORPH_DIMS)} (the seven "
            "links, or the links and the camera mount)"
        )
    return width


LOWDIM_BYTES = 4 * sum(_WIDTHS.values())
"""Bytes a sample's low-dimensional arrays take in memory: 68 float32 (goal 7, task 4, morph 7,
privileged 42, action 8), 272."""
INDEX_BYTES = 16
"""Bytes a sample's index takes: its episode and its step within it, int64 each."""
STATISTICS_BYTES = 2 * 8 * max(_WIDTHS.values())
"""Bytes a sample adds while `statistics()` runs: `Statistics.from_arrays` takes the moments of
each array in float64, holding a copy of the widest one (privileged, 42) and its deviations at
once (672); freed before training starts."""
MEMORY_ENV = "PRISM_MEMORY_AVAILABLE"
"""Environment variable: the bytes of memory a dataset may take, in place of what the machine
reports (`available_memory`); for a smaller limit than the machine's, or to override a wrong one."""


RELABELLED = "policy+expert-labels"
"""Episode `source` of DAgger rollouts: a policy drove, the expert labelled every state. Their
labels hold whether or not the rollout succeeded, so `successful_only` keeps them."""
PERTURBED = "expert-perturbed"
"""Episode `source` of `magic perturb`: unrelated expert-labelled states near a demonstration
(`morphgym.perturb.SOURCE`, copied: prism may not import morphgym)."""
NOT_TRAJECTORIES = frozenset({RELABELLED, PERTURBED})
"""Sources whose next step's label is not the expert's continuation from a step: perturbed frames
are unrelated states, and in a DAgger rollout the policy chose where the next state lies. An
action chunk (`PrismDataset.chunk_rows`) takes only its first label from them."""


def dataset_files(source: str | Path | Sequence[str | Path]) -> list[Path]:
    """The shard files of a dataset: every `*.hdf5` of a folder (sorted by name), or given files.

    Raises:
        DatasetError: a path does not exist, or no shard is found.
    """
    sources = [source] if isinstance(source, str | Path) else list(source)
    files: list[Path] = []
    for item in map(Path, sources):
        if item.is_dir():
            files.extend(sorted(p for p in item.glob("*.hdf5") if p.is_file()))
        elif item.is_file():
            files.append(item)
        else:
            raise DatasetError(f"dataset path {str(item)!r} does not exist")
    if not files:
        raise DatasetError(f"no *.hdf5 shard found in {[str(s) for s in sources]}")
    return files


def _episode_names(f: h5py.File, path: Path) -> list[str]:
    if "data" not in f:
        raise DatasetError(f"{path}: no /data group")
    names = list(f["data"].keys())
    bad = [n for n in names if not _EPISODE.match(n)]
    if bad:
        raise DatasetError(f"{path}: episode groups must be named demo_<k>, found {bad[:3]}")
    return sorted(names, key=lambda n: int(n[len("demo_") :]))


def _attribute(node: h5py.HLObject, name: str) -> Any:
    """An HDF5 attribute as a plain Python value (None when absent)."""
    value = node.attrs.get(name)
    if isinstance(value, np.generic):
        value = value.item()
    return value.decode() if isinstance(value, bytes) else value


def _check_root(f: h5py.File, path: Path) -> int:
    """Check the root attributes; return the image size [px]."""
    fmt = _attribute(f, "format")
    if fmt != DATASET_FORMAT:
        raise DatasetError(f"{path}: format attribute is {fmt!r}, expected {DATASET_FORMAT!r}")
    version = _attribute(f, "format_version")
    if version not in DATASET_FORMAT_VERSIONS:
        raise DatasetError(
            f"{path}: format_version {version!r} is not supported; this reader reads version "
            f"{' or '.join(map(str, DATASET_FORMAT_VERSIONS))} (docs/dataset.md; version 2 added "
            "obs/privileged/ee_cmd): collect the data again with this morphgym"
        )
    size = _attribute(f, "image_size")
    if not isinstance(size, int) or size < 1:
        raise DatasetError(f"{path}: image_size attribute is {size!r}, expected an int >= 1")
    return size


def _check_episode(group: h5py.Group, where: str, size: int, morph_width: int = MORPH_DIM) -> int:
    """Check an episode's datasets against the schema from their metadata alone; return T."""
    steps = _attribute(group, "num_steps")
    if not isinstance(steps, int) or steps < 0:
        raise DatasetError(f"{where}: num_steps attribute is {steps!r}, expected an int >= 0")
    for name, parts in _parts(morph_width).items():
        for path, width in parts:
            if path not in group:
                raise DatasetError(f"{where}: dataset {path!r} is missing")
            shape = group[path].shape
            if shape != (steps, width):
                label = name if len(parts) == 1 else path
                raise DatasetError(
                    f"{where}: {label} has shape {shape}, expected ({steps}, {width}) "
                    f"(num_steps = {steps})"
                )
    if "obs/image" not in group:
        raise DatasetError(f"{where}: dataset 'obs/image' is missing")
    image = group["obs/image"]
    if image.shape != (steps, size, size, 3) or image.dtype != np.uint8:
        raise DatasetError(
            f"{where}: obs/image is {image.dtype} {image.shape}, expected uint8 "
            f"({steps}, {size}, {size}, 3)"
        )
    return steps


def _open(path: Path) -> h5py.File:
    try:
        return h5py.File(path, "r")
    except OSError as err:
        raise DatasetError(f"{path}: not a readable HDF5 file ({err})") from err


def memory_needed(samples: int, image_size: int = 0, cache_images: bool = False) -> int:
    """Peak bytes one process takes to hold `samples` steps and compute their statistics:
    N · (`LOWDIM_BYTES` + `INDEX_BYTES` + `STATISTICS_BYTES`), plus N·H·W·3 with `cache_images`."""
    image = 3 * image_size**2 if cache_images else 0
    return samples * (LOWDIM_BYTES + INDEX_BYTES + STATISTICS_BYTES + image)


_CGROUPS = (  # limit, usage, stat file, its page cache that can be dropped: cgroup v2, then v1
    ("memory.max", "memory.current", "memory.stat", "inactive_file"),
    ("memory/memory.limit_in_bytes", "memory/memory.usage_in_bytes", "memory/memory.stat",
     "total_inactive_file"),
)  # fmt: skip


def available_memory() -> int | None:
    """Bytes of memory a new dataset may take on this machine, None when unknown.

    `PRISM_MEMORY_AVAILABLE` (`MEMORY_ENV`) when set; else the smaller of MemAvailable
    (/proc/meminfo; `os.sysconf`'s free pages where there is none) and what the memory cgroup
    still grants (its limit less its use without droppable page cache): in a container
    MemAvailable is the host's, and the cgroup's limit is what kills.

    Raises:
        ConfigError: `PRISM_MEMORY_AVAILABLE` is not a whole number of bytes.
    """
    if raw := os.environ.get(MEMORY_ENV):
        try:
            return int(raw)
        except ValueError:
            raise ConfigError(f"{MEMORY_ENV}={raw!r} must be a whole number of bytes") from None
    known = []
    try:
        info = dict(line.split(":", 1) for line in Path("/proc/meminfo").read_text().splitlines())
        known.append(int(info["MemAvailable"].split()[0]) * 1024)  # kB
    except (OSError, KeyError, ValueError):
        with contextlib.suppress(AttributeError, ValueError, OSError):
            known.append(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    root = Path("/sys/fs/cgroup")
    for limit, usage, stat, cache in _CGROUPS:
        try:  # no such files, or the limit "max": no limit of this layout
            stats = dict(line.split() for line in (root / stat).read_text().splitlines())
            used = int((root / usage).read_text()) - int(stats.get(cache, 0))
            known.append(int((root / limit).read_text()) - used)
            break
        except (OSError, ValueError):
            continue
    return min(known) if known else None


def human_bytes(count: float) -> str:
    """`count` bytes with a binary unit: `1.5 GiB`."""
    unit = 0
    while abs(count) >= 1024 and unit < 4:
        count, unit = count / 1024, unit + 1
    return f"{count:.1f} {('B', 'KiB', 'MiB', 'GiB', 'TiB')[unit]}"


def check_memory(
    sources: Sequence[str | Path], samples: int, image_size: int, cache_images: bool
) -> None:
    """Refuse a dataset whose arrays would not fit into this machine's memory: `memory_needed`
    for each of torchrun's `LOCAL_WORLD_SIZE` processes (each holds its own copy).

    Raises:
        DatasetError: the need exceeds `available_memory()`, naming the dataset, both figures
            and what to do.
    """
    available = available_memory()
    processes = Distributed.from_environment().local_world_size
    needed = processes * memory_needed(samples, image_size, cache_images)
    if available is None or needed <= available:
        return
    per = f"{LOWDIM_BYTES} B arrays + {INDEX_BYTES} B index + {STATISTICS_BYTES} B statistics"
    per += f" + {3 * image_size**2} B cached image" if cache_images else ""
    more = f" and {len(sources) - 3} more" if len(sources) > 3 else ""
    copies = f"; {processes} processes on this machine, a copy each" if processes > 1 else ""
    remedy = "train without cache_images (images stay on disk), " if cache_images else ""
    raise DatasetError(
        f"dataset {', '.join(map(str, sources[:3]))}{more}: {samples:,} samples need "
        f"{human_bytes(needed)} ({needed:,} bytes) of memory ({per} a sample{copies}) but "
        f"{human_bytes(available)} ({available:,} bytes) are available: {remedy}train on fewer "
        "shards or folders, with fewer processes per machine, or on a machine with more memory "
        f"({MEMORY_ENV}=<bytes> sets the available figure where the machine's is wrong)"
    )


def _check_chunk(action_chunk: object) -> None:
    """Refuse an `action_chunk` that is not an integer >= 1, naming it."""
    if not isinstance(action_chunk, int) or isinstance(action_chunk, bool) or action_chunk < 1:
        raise ConfigError(f"action_chunk={action_chunk!r} must be an integer >= 1")


class PrismDataset(torch.utils.data.Dataset):
    """Every step of every (successful) episode of a dataset, as training samples.

    Args:
        source: a dataset folder (every `*.hdf5` in it, sorted by name), one shard file, or a list.
        cache_images: read all images into memory now (for small sets; N·H·W·3 bytes).
        load_images: return images; `False` skips them (for `privileged-bc`).
        successful_only: skip episodes whose `success` attribute is false, except DAgger's
            relabelled rollouts (`source` = `policy+expert-labels`).
        action_chunk: k, the actions a sample carries (`model.action_chunk`): 1 = its own only;
            see `Batch` and `chunk_rows`. `with_action_chunk` gives the same data with another k.

    Raises:
        DatasetError: a file or episode does not follow `docs/dataset.md`, the shards disagree on
            the image size, no step is left, or the arrays would not fit into memory
            (`check_memory`; checked from the files' shapes before any array is read).
    """

    def __init__(
        self,
        source: str | Path | Sequence[str | Path],
        *,
        cache_images: bool = False,
        load_images: bool = True,
        successful_only: bool = True,
        action_chunk: int = 1,
    ) -> None:
        _check_chunk(action_chunk)
        self.action_chunk = action_chunk
        self.files = dataset_files(source)
        self.load_images = load_images
        self.image_size = 0
        self.morph_width = 0  # 7, or 10 where the camera mount is part of the design
        self._episodes: list[tuple[int, str]] = []  # (file index, path of its images)
        lengths: list[int] = []
        trajectory: list[bool] = []  # per episode: its steps follow each other (`chunk_rows`)
        for file_index, path in enumerate(self.files):  # shapes only: nothing is read yet
            with _open(path) as f:
                size = _check_root(f, path)
                if self.image_size and size != self.image_size:
                    raise DatasetError(
                        f"{path}: image_size {size} differs from {self.image_size} of "
                        f"{self.files[0]}; one dataset holds one image size"
                    )
                self.image_size = size
                for name in _episode_names(f, path):
                    group = f["data"][name]
                    kind = _attribute(group, "source")  # absent in old shards: `expert`
                    relabelled = kind == RELABELLED
                    if successful_only and not relabelled and _attribute(group, "success") is False:
                        continue
                    where = f"{path}:/data/{name}"
                    width = _morph_width(group, where)
                    if self.morph_width and width != self.morph_width:
                        raise DatasetError(
                            f"{where}: morph has {width} columns where the episodes before had "
                            f"{self.morph_width}; one dataset holds designs of one kind (with the "
                            "camera mount or without)"
                        )
                    self.morph_width = width
                    steps = _check_episode(group, where, size, width)
                    if steps == 0:
                        continue
                    self._episodes.append((file_index, f"data/{name}/obs/image"))
                    lengths.append(steps)
                    trajectory.append(kind not in NOT_TRAJECTORIES)
        if not lengths:
            raise DatasetError(f"no (successful) step in {[str(p) for p in self.files]}")
        sources = [source] if isinstance(source, str | Path) else list(source)
        cached = cache_images and load_images
        check_memory(sources, sum(lengths), self.image_size, cached)
        self.lowdim = self._read_lowdim(lengths)  # (N, width) float32 by key
        self._episode_of = np.repeat(np.arange(len(lengths), dtype=np.int64), lengths)  # (N,)
        starts = np.cumsum([0, *lengths[:-1]])
        self._step_of = np.arange(len(self)) - np.repeat(starts, lengths)  # (N,)
        self._length = np.asarray(lengths, dtype=np.int64)  # (E,) steps per episode
        self._trajectory = np.asarray(trajectory, dtype=bool)  # (E,)
        self._pid = os.getpid()
        self._handles: dict[int, h5py.File] = {}
        self._images: dict[int, h5py.Dataset] = {}
        self._cache: np.ndarray | None = None
        if cached:
            self._cache = self._read_images(np.arange(len(self)))
            self._close()

    def _read_lowdim(self, lengths: list[int]) -> dict[str, np.ndarray]:
        """The episodes' (steps `lengths`) low-dimensional arrays, each episode read straight
        into its rows of one (N, width) array: no second copy, so no peak above what is kept."""
        widths = {**_WIDTHS, "morph": self.morph_width}
        lowdim = {key: np.empty((sum(lengths), w), np.float32) for key, w in widths.items()}
        rows = zip(self._episodes, np.cumsum([0, *lengths[:-1]]), lengths, strict=True)
        for file_index, episodes in itertools.groupby(rows, key=lambda row: row[0][0]):
            with _open(self.files[file_index]) as f:
                for (_, image_path), start, steps in episodes:
                    group = f[image_path.removesuffix("/obs/image")]
                    for key, parts in _parts(self.morph_width).items():
                        column = 0
                        for path, width in parts:
                            lowdim[key][start : start + steps, column : column + width] = group[
                                path
                            ]
                            column += width
        return lowdim

    @property
    def num_episodes(self) -> int:
        """Number of episodes read."""
        return len(self._episodes)

    def __len__(self) -> int:
        return len(self._episode_of)

    def statistics(self) -> Statistics:
        """Normalisation statistics over every sample."""
        return Statistics.from_arrays(
            privileged=self.lowdim["privileged"],
            morph=self.lowdim["morph"],
            goal=self.lowdim["goal"],
            action=self.lowdim["action"],
            image_size=self.image_size,
        )

    def with_action_chunk(self, action_chunk: int) -> PrismDataset:
        """This dataset with samples of `action_chunk` actions (see `Batch`): itself when it has
        that k already, else a shallow copy sharing the arrays (and the image cache)."""
        if action_chunk == self.action_chunk:
            return self
        _check_chunk(action_chunk)
        other = copy.copy(self)
        other.action_chunk = action_chunk
        other._handles, other._images = {}, {}  # each opens its own files
        return other

    def chunk_rows(self, indices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The samples whose actions make the chunks of samples `indices` (B,), k = `action_chunk`.

        Slot j of sample t (step s of its episode) is step s + j of the same episode, valid when
        the episode has it and is a trajectory (not `NOT_TRAJECTORIES`; there only slot 0 is).

        Returns:
            `(rows, mask)`: (B, k) int64 sample indices, an invalid slot pointing at the sample
            itself, and (B, k) float32, 1 where the slot is valid.
        """
        episode = self._episode_of[indices]  # (B,)
        left = self._length[episode] - self._step_of[indices]  # (B,) steps s … end, >= 1
        slots = np.arange(self.action_chunk)  # (k,)
        valid = (slots < left[:, None]) & (self._trajectory[episode][:, None] | (slots == 0))
        rows = indices[:, None] + np.where(valid, slots, 0)  # episodes are contiguous rows
        return rows, valid.astype(np.float32)

    def __getitem__(self, index: int | Sequence[int] | np.ndarray) -> Batch:
        """One sample (`index` an int) or a batch (`index` a sequence of ints); see `Batch`."""
        scalar = np.ndim(index) == 0
        indices = np.atleast_1d(np.asarray(index, dtype=np.int64))
        if indices.size and (indices.min() < -len(self) or indices.max() >= len(self)):
            raise IndexError(f"index out of range for a dataset of {len(self)} samples")
        indices = indices % len(self)
        batch = {key: values[indices] for key, values in self.lowdim.items()}
        if self.action_chunk > 1:
            rows, batch["action_chunk_mask"] = self.chunk_rows(indices)
            batch["action_chunk"] = self.lowdim["action"][rows]  # (B, k, 8)
            goal = self.lowdim["privileged"][rows[..., None], EE_GOAL_QUAT]  # (B, k, 4)
            batch["action_chunk_ee_goal_quat"] = goal
        if self.load_images:
            batch["image"] = (
                self._cache[indices] if self._cache is not None else self._read_images(indices)
            )
        if scalar:
            return {key: value[0] for key, value in batch.items()}
        return batch

    def _read_images(self, indices: np.ndarray) -> np.ndarray:
        size = self.image_size
        out = np.empty((len(indices), size, size, 3), dtype=np.uint8)
        for row, i in enumerate(indices):
            self._image_dataset(int(self._episode_of[i])).read_direct(
                out, np.s_[int(self._step_of[i])], np.s_[row]
            )
        return out

    def _image_dataset(self, episode: int) -> h5py.Dataset:
        if self._pid != os.getpid():  # a forked worker: the parent's HDF5 handles are not ours
            self._handles, self._images, self._pid = {}, {}, os.getpid()
        dataset = self._images.get(episode)
        if dataset is None:
            file_index, path = self._episodes[episode]
            handle = self._handles.get(file_index)
            if handle is None:
                handle = self._handles[file_index] = h5py.File(self.files[file_index], "r")
            dataset = self._images[episode] = handle[path]
        return dataset

    def _close(self) -> None:
        for handle in self._handles.values():
            handle.close()
        self._handles, self._images = {}, {}

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_handles"], state["_images"] = {}, {}
        return state


HOLD_MOTION = 1e-3  # [m]: an action that moves the hand less than this and turns it
HOLD_TURN = np.deg2rad(1.0)  # [rad] less than this is a hold frame (see `hold_frames`)


def with_target_rotation(batch: dict[str, Any]) -> dict[str, Any]:
    """The batch with its action quaternions replaced by the raw privileged `ee_goal` orientation:
    the labels of `rotation_action="target"` (`PRISMConfig`). Call it before `MagicModel.prepare`.
    A chunk's labels (`action_chunk`) take the orientation of their own step, slot by slot."""
    goal = torch.as_tensor(batch["privileged"])[:, EE_GOAL_QUAT]
    out = {**batch, "action": _with_quaternion(batch["action"], goal)}
    if "action_chunk" in batch:
        chunk_goal = batch["action_chunk_ee_goal_quat"]
        out["action_chunk"] = _with_quaternion(batch["action_chunk"], chunk_goal)
    return out


def _with_quaternion(action: Any, quat: Any) -> torch.Tensor:
    """A copy of the actions (..., 8) with the quaternions (..., 4) in place of theirs."""
    action = torch.as_tensor(action).clone()
    action[..., ACTION_QUAT] = torch.as_tensor(quat).to(action.dtype)
    return action


def hold_frames(actions: np.ndarray) -> np.ndarray:
    """(N,) bool: the frames whose action (N, 8) moves the ee < 1 mm and turns it < 1°.

    In reach demonstrations they are ~68 % of the frames: the 20-step hold at the goal.
    """
    motion = np.linalg.norm(actions[:, ACTION_XYZ], axis=-1)
    w = np.clip(np.abs(actions[:, ACTION_QUAT.start]), 0.0, 1.0)
    turn = 2.0 * np.arccos(w)
    return (motion < HOLD_MOTION) & (turn < HOLD_TURN)


class StepBatchSampler(torch.utils.data.Sampler[np.ndarray]):
    """Sample indices of training steps `start … stop − 1`.

    Step k takes positions k·B … (k+1)·B − 1 of an endless stream of permutations of the dataset,
    one per epoch, seeded by (seed, epoch): the batch of step k does not depend on where the run
    started, so a resumed run sees the same data as an uninterrupted one.

    Args:
        num_samples: N, the dataset length.
        batch_size: B.
        seed: seed of the permutations.
        start: first step.
        stop: one past the last step.
        weights: optional (N,) sampling weights; then step k draws its B indices with replacement,
            with probabilities ∝ weights, from a generator seeded by (seed, k) instead.
    """

    def __init__(
        self,
        num_samples: int,
        batch_size: int,
        seed: int,
        start: int,
        stop: int,
        weights: np.ndarray | None = None,
    ) -> None:
        self.num_samples, self.batch_size, self.seed = num_samples, batch_size, seed
        self.start, self.stop = start, stop
        self.probabilities = None
        if weights is not None:
            weights = np.asarray(weights, dtype=np.float64)
            if weights.shape != (num_samples,) or not np.all(weights >= 0) or weights.sum() <= 0:
                raise ConfigError(
                    f"sampling weights must be {num_samples} numbers >= 0 with a positive sum; "
                    f"got shape {weights.shape}"
                )
            self.probabilities = weights / weights.sum()

    def __len__(self) -> int:
        return max(0, self.stop - self.start)

    def _permutation(self, epoch: int) -> np.ndarray:
        return np.random.default_rng([self.seed, epoch]).permutation(self.num_samples)

    def __iter__(self) -> Iterator[np.ndarray]:
        if self.probabilities is not None:
            for step in range(self.start, self.stop):
                rng = np.random.default_rng([self.seed, step])
                yield rng.choice(self.num_samples, self.batch_size, p=self.probabilities)
            return
        position = self.start * self.batch_size
        epoch, offset = divmod(position, self.num_samples)
        order = self._permutation(epoch)
        for _ in range(len(self)):
            parts, missing = [], self.batch_size
            while missing:
                take = min(missing, self.num_samples - offset)
                parts.append(order[offset : offset + take])
                offset, missing = offset + take, missing - take
                if offset == self.num_samples:
                    epoch, offset = epoch + 1, 0
                    order = self._permutation(epoch)
            yield np.concatenate(parts)
