"""Checkpoints: one file, loadable with `torch.load(weights_only=True)` (no code is unpickled).

The file holds a dict of plain values: `format`, `format_version`, `step`, `config` and `stats`
(JSON text), `model` (the state dict: tensors only), `optimizer` (Adam's state dict: tensors,
numbers, lists and dicts) and, for a run with `ema_decay` > 0, `ema` (the averaged weights, a state
dict like `model`; absent otherwise, so older files read as before). Every source of randomness
of a run is seeded from (seed, step), so these are all a resumed run needs to take exactly the step
the killed one would have taken.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from prism.config import PRISMConfig
from prism.errors import CheckpointError, ConfigError
from prism.schema import DATASET_FORMAT_VERSION, PRIVILEGED_DIM
from prism.stats import Statistics

CHECKPOINT_FORMAT = "prism-checkpoint"
CHECKPOINT_VERSION = 1
CHECKPOINT_NAME = "checkpoint.pt"
"""File name of the latest checkpoint inside a run folder."""


@dataclass(frozen=True)
class Checkpoint:
    """The contents of a checkpoint file."""

    step: int
    """Optimiser steps taken."""
    config: PRISMConfig
    """The run's configuration."""
    stats: Statistics
    """The normalisation statistics."""
    model: dict[str, torch.Tensor]
    """`MagicModel` state dict."""
    optimizer: dict[str, Any]
    """Adam state dict."""
    ema: dict[str, torch.Tensor] | None = None
    """The exponential moving average of the weights (`PRISMConfig.ema_decay`), or None."""


def checkpoint_path(path: str | Path) -> Path:
    """The checkpoint file of a run folder, or `path` itself when it is a file."""
    path = Path(path)
    return path / CHECKPOINT_NAME if path.is_dir() else path


def save_checkpoint(path: str | Path, checkpoint: Checkpoint) -> None:
    """Write atomically: to `<path>.tmp`, then rename over `path`."""
    path = Path(path)
    payload = {
        "format": CHECKPOINT_FORMAT,
        "format_version": CHECKPOINT_VERSION,
        "step": checkpoint.step,
        "config": json.dumps(checkpoint.config.to_dict()),
        "stats": json.dumps(checkpoint.stats.to_dict()),
        "model": checkpoint.model,
        "optimizer": checkpoint.optimizer,
    }
    if checkpoint.ema is not None:
        payload["ema"] = checkpoint.ema
    tmp = path.with_name(path.name + ".tmp")
    torch.save(payload, tmp)
    os.replace(tmp, path)


def load_checkpoint(path: str | Path, map_location: str | torch.device = "cpu") -> Checkpoint:
    """Read a checkpoint file (or the checkpoint of a run folder).

    Raises:
        CheckpointError: the file is missing, truncated, not a torch file, or not a prism checkpoint
            of a version this code reads.
    """
    path = checkpoint_path(path)
    if not path.is_file():
        raise CheckpointError(f"no checkpoint at {str(path)!r}")
    try:
        payload = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as err:  # torch raises many kinds for a malformed or refused file
        raise CheckpointError(
            f"{path}: cannot be read as a checkpoint (truncated, or not a file written by prism): "
            f"{type(err).__name__}: {str(err).splitlines()[0] if str(err) else ''}"
        ) from err
    fmt = payload.get("format") if isinstance(payload, dict) else None
    if fmt != CHECKPOINT_FORMAT:
        raise CheckpointError(
            f"{path}: not a prism checkpoint (format {fmt!r}, expected {CHECKPOINT_FORMAT!r})"
        )
    version = payload.get("format_version")
    if version != CHECKPOINT_VERSION:
        raise CheckpointError(
            f"{path}: checkpoint format_version {version!r} is not supported; this code reads "
            f"version {CHECKPOINT_VERSION}"
        )
    try:
        config = PRISMConfig.from_dict(json.loads(payload["config"]))
        raw = json.loads(payload["stats"])
        width = len(raw.get("privileged_mean", ()))
        if width != PRIVILEGED_DIM:
            raise CheckpointError(
                f"{path}: trained on {width} privileged numbers per step, this prism reads "
                f"{PRIVILEGED_DIM} (dataset format {DATASET_FORMAT_VERSION}; format 1 had 35, "
                "format 2 added obs/privileged/ee_cmd): train the policy again on data collected now"
            )
        stats = Statistics.from_dict(raw)
        checkpoint = Checkpoint(
            step=int(payload["step"]),
            config=config,
            stats=stats,
            model=payload["model"],
            optimizer=payload["optimizer"],
            ema=payload.get("ema"),
        )
    except (KeyError, TypeError, AttributeError, json.JSONDecodeError, ConfigError) as err:
        raise CheckpointError(f"{path}: malformed prism checkpoint: {err!r}") from err
    return checkpoint
