"""``magic export --format lerobot``: a morphgym dataset folder as a LeRobot dataset, format v3.0.

Written with numpy, pyarrow, pandas and PyAV alone, not with lerobot: every lerobot from 0.5.0
needs Python >= 3.12 (this project runs on 3.11), while the format is one (``codebase_version``
"v3.0" in lerobot 0.4.4, 0.6.1 and 0.7.1). The layout, as ``lerobot.datasets`` writes it:

- ``meta/info.json``: fps, the features, the totals, the path templates;
- ``meta/stats.json``: each feature's statistics (:mod:`morphgym.export.stats`);
- ``meta/tasks.parquet``: one row per task string, the string the pandas index (lerobot reads
  ``tasks.iloc[task_index].name``), with a ``task_index`` column;
- ``meta/episodes/chunk-000/file-000.parquet``: one row per episode in episode order: its task,
  length, the global frame range ``[dataset_from_index, dataset_to_index)``, its data and video
  file and time span, its statistics;
- ``data/chunk-CCC/file-FFF.parquet``: one row per frame, episodes in order, a new file once one
  holds 100 MiB (1000 files a chunk);
- ``videos/observation.images.onboard/chunk-CCC/file-FFF.mp4`` (``--video av1|h264``): the
  frames of consecutive episodes, a new file past 200 MiB.

Frame t of an episode is the observation before action t, the action, and what the step did
(``next.done``, ``next.success``); ``timestamp`` = t / fps, fps the control rate. Without video the
images are PNG inside the parquet (lerobot's ``image`` dtype): lossless. With video they are
encoded as lerobot encodes them (yuv420p, a keyframe every 2 frames, crf 30): lossy, smaller. The
``action`` is the label (``actions``), the one a policy learns; where DART executed another
(``executed_actions``) it is not exported. The export is written into ``<out>.tmp-…`` and renamed
when complete (:func:`morphgym.export.folders.staged`).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import h5py
import numpy as np
from tqdm import tqdm

from morphgym import constants as C
from morphgym.dataset import episode_groups, read_observations
from morphgym.errors import ExportError
from morphgym.export.folders import check_design, design_names, source_shards, staged
from morphgym.export.lerobot_files import (
    CHUNKS_SIZE,
    DATA_FILE_MB,
    DATA_PATH,
    FPS,
    IMAGE,
    VIDEO_FILE_MB,
    VIDEO_PATH,
    DataFiles,
    VideoFiles,
)
from morphgym.export.stats import Stats, aggregate, image_stats, vector_stats
from morphgym.perturb import SOURCE as PERTURBED  # frames near a demonstration, no trajectory
from morphgym.schema import POSE_NAMES, PRIVILEGED_KEYS, PRIVILEGED_NAMES
from morphgym.task_table import TASK_TABLE

CODEBASE_VERSION = "v3.0"
#: One file of episode rows: a row is a few kB, lerobot's 100 MiB limit is far.
EPISODES_PATH = "meta/episodes/chunk-000/file-000.parquet"
#: Names of the entries of each vector feature.
STATE_NAMES = (
    *(f"goal.{n}" for n in POSE_NAMES),
    *(f"task.{s.name}" for s in TASK_TABLE),
)
ENVIRONMENT_NAMES = tuple(f"{k}.{n}" for k in PRIVILEGED_KEYS for n in PRIVILEGED_NAMES[k])
ACTION_NAMES = ("dx", "dy", "dz", "qw", "qx", "qy", "qz", "finger")
#: LeRobot's own columns of every frame.
_INDEX_COLUMNS = ("timestamp", "frame_index", "episode_index", "index", "task_index")


def features(
    image_size: int, video: bool, design: tuple[str, ...] = C.LINKS
) -> dict[str, dict[str, Any]]:
    """The dataset's features (``meta/info.json``), in the order of the data's columns;
    ``observation.morphology`` holds the design variables ``design`` (the shards'
    ``design_variables``: the seven links, or the links and the camera mount)."""

    def vector(names: tuple[str, ...]) -> dict[str, Any]:
        return {"dtype": "float32", "shape": [len(names)], "names": list(names)}

    def scalar(dtype: str) -> dict[str, Any]:
        return {"dtype": dtype, "shape": [1], "names": None}

    return {
        IMAGE: {
            "dtype": "video" if video else "image",
            "shape": [image_size, image_size, 3],
            "names": ["height", "width", "channels"],
        },
        "observation.state": vector(STATE_NAMES),  # what the onboard policy reads besides pixels
        "observation.environment_state": vector(ENVIRONMENT_NAMES),  # privileged
        "observation.morphology": vector(design),
        "action": vector(ACTION_NAMES),
        "next.success": scalar("bool"),
        "next.done": scalar("bool"),
        **{key: scalar("float32" if key == "timestamp" else "int64") for key in _INDEX_COLUMNS},
    }


def episode_frames(group: h5py.Group, episode: int, first: int, task: int) -> dict[str, np.ndarray]:
    """The frames of one episode (HDF5 group) by feature, each with a leading axis over its T steps.

    Args:
        group: the episode (``data/demo_<k>``).
        episode: its episode index in the export.
        first: the global index of its first frame.
        task: its task index.
    """
    obs = read_observations(group)
    steps = int(group.attrs["num_steps"])
    done = np.arange(steps) == steps - 1
    return {
        IMAGE: obs["image"],
        "observation.state": np.concatenate([obs["goal"], obs["task"]], axis=1),
        "observation.environment_state": np.concatenate(
            [obs["privileged"][k] for k in PRIVILEGED_KEYS], axis=1
        ),
        "observation.morphology": obs["morph"],
        "action": group["actions"][()],
        "next.success": done & bool(group.attrs["success"]),  # success ends an episode
        "next.done": done,
        "timestamp": (np.arange(steps) / FPS).astype(np.float32),
        "frame_index": np.arange(steps, dtype=np.int64),
        "episode_index": np.full(steps, episode, dtype=np.int64),
        "index": np.arange(first, first + steps, dtype=np.int64),
        "task_index": np.full(steps, task, dtype=np.int64),
    }


def is_lerobot(folder: Path) -> bool:
    """Whether ``folder`` holds a finished LeRobot dataset (its info.json comes last)."""
    return (Path(folder) / "meta" / "info.json").is_file()


def export_lerobot(data: Path, out: Path, video: str = "none", overwrite: bool = False) -> Path:
    """Writes the dataset folder ``data`` as the LeRobot dataset ``out``; returns ``out``.

    Args:
        data: a morphgym dataset folder (format 2 or 3).
        out: the LeRobot dataset folder to write.
        video: ``none`` (PNG frames in the parquet) or ``av1`` / ``h264`` (an mp4 video).
        overwrite: replace an earlier export at ``out``.

    Raises:
        ExportError: no readable shard or no episode in ``data``, shards of several design
            widths, ``out`` in the way, a codec this PyAV lacks, or an odd image size with video
            (yuv420p halves both sides).
    """
    shards = source_shards(data)
    image_size = int(shards[0]["image_size"])
    design = design_names(shards[0])  # one for all shards (source_shards checks)
    if video != "none" and image_size % 2:
        raise ExportError(f"--video {video} needs an even image size, the data's is {image_size}")
    names = []
    for group in episode_groups(data):
        if group.attrs.get("source") == PERTURBED:
            raise ExportError(
                f"{group.file.filename}:{group.name} is {PERTURBED}: unrelated states, no "
                "trajectory; export the folder of the demonstrations instead"
            )
        check_design(group, design)
        names.append(str(group.attrs["task"]))
    if not names:
        raise ExportError(f"{data} holds no episode")
    # the tasks present, in the task table's order
    instructions = {s.name: s.instruction for s in TASK_TABLE if s.name in names}
    task_index = {name: i for i, name in enumerate(instructions)}
    feats = features(image_size, video != "none", design)
    with staged(out, is_lerobot, overwrite) as root:
        frames_file = DataFiles(root, feats)
        videos = VideoFiles(root, video) if video != "none" else None
        rows: list[dict[str, Any]] = []
        per_episode: list[dict[str, Stats]] = []
        first = 0
        groups = tqdm(episode_groups(data), total=len(names), desc="export lerobot", unit="ep")
        for episode, group in enumerate(groups):
            task = str(group.attrs["task"])
            frames = episode_frames(group, episode, first, task_index[task])
            steps = len(frames["index"])
            stats = {k: (image_stats if k == IMAGE else vector_stats)(v) for k, v in frames.items()}
            row: dict[str, Any] = {
                "episode_index": episode,
                "tasks": [instructions[task]],
                "length": steps,
                **frames_file.add(frames),
                "dataset_from_index": first,
                "dataset_to_index": first + steps,
                **(videos.add(frames[IMAGE]) if videos is not None else {}),
                **{f"stats/{k}/{n}": v.tolist() for k, st in stats.items() for n, v in st.items()},
                "meta/episodes/chunk_index": 0,
                "meta/episodes/file_index": 0,
            }
            rows.append(row)
            per_episode.append(stats)
            first += steps
        frames_file.close()
        if videos is not None:
            videos.close()
            feats[IMAGE]["info"] = videos.info()
        _write_meta(root, rows, per_episode, list(instructions.values()), feats)
    return Path(out)


def _write_meta(
    root: Path,
    rows: list[dict[str, Any]],
    per_episode: list[dict[str, Stats]],
    tasks: list[str],
    feats: dict[str, dict[str, Any]],
) -> None:
    """Writes ``meta/``: the episodes, the tasks, the statistics and, last, info.json."""
    import pandas as pd
    import pyarrow as pa
    import pyarrow.parquet as pq

    (root / EPISODES_PATH).parent.mkdir(parents=True)
    pq.write_table(pa.Table.from_pylist(rows), root / EPISODES_PATH)
    # the strings as the pandas index, as lerobot writes and reads them
    pd.DataFrame({"task_index": range(len(tasks))}, index=tasks).to_parquet(
        root / "meta" / "tasks.parquet"
    )
    totals = {k: aggregate([s[k] for s in per_episode]) for k in feats}
    stats = {k: {n: v.tolist() for n, v in st.items()} for k, st in totals.items()}
    (root / "meta" / "stats.json").write_text(json.dumps(stats, indent=4))
    info = {
        "codebase_version": CODEBASE_VERSION,
        "robot_type": "morphgym",
        "total_episodes": len(rows),
        "total_frames": rows[-1]["dataset_to_index"],
        "total_tasks": len(tasks),
        "chunks_size": CHUNKS_SIZE,
        "data_files_size_in_mb": DATA_FILE_MB,
        "video_files_size_in_mb": VIDEO_FILE_MB,
        "fps": FPS,
        "splits": {"train": f"0:{len(rows)}"},
        "data_path": DATA_PATH,
        "video_path": VIDEO_PATH if feats[IMAGE]["dtype"] == "video" else None,
        "features": feats,
    }
    (root / "meta" / "info.json").write_text(json.dumps(info, indent=4))
