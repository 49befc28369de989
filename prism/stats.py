"""Normalisation statistics: computed once from a dataset and saved with the model.

Inputs (privileged state, morphology, goal) and the xyz / finger actions are standardised to zero
mean and unit variance; the action quaternion is left as it is (it is a unit vector). A feature
with (numerically) zero spread, such as the morphology of a fixed-design dataset, is only centred.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from prism.errors import CheckpointError, DatasetError
from prism.schema import ACTION_DIM, ACTION_QUAT, GOAL_DIM, MORPH_DIM, MORPH_DIMS, PRIVILEGED_DIM

MIN_STD = 1e-6
"""Spreads below this are replaced by 1 (the feature is only centred)."""

_WIDTHS = {"privileged": PRIVILEGED_DIM, "morph": MORPH_DIM, "goal": GOAL_DIM, "action": ACTION_DIM}


def _moments(values: np.ndarray) -> tuple[tuple[float, ...], tuple[float, ...]]:
    values = np.asarray(values, dtype=np.float64)
    std = values.std(axis=0)
    std = np.where(std < MIN_STD, 1.0, std)
    return tuple(values.mean(axis=0).tolist()), tuple(std.tolist())


@dataclass(frozen=True)
class Statistics:
    """Per-feature mean and standard deviation of the model's inputs and targets."""

    image_size: int
    """H = W of the training images [px]."""
    num_samples: int
    """Number of samples the statistics were computed from."""
    privileged_mean: tuple[float, ...]
    """(42,) mean of the flattened privileged state."""
    privileged_std: tuple[float, ...]
    """(42,) standard deviation of the flattened privileged state."""
    morph_mean: tuple[float, ...]
    """(7,) mean of the link deltas [m]."""
    morph_std: tuple[float, ...]
    """(7,) standard deviation of the link deltas [m]."""
    goal_mean: tuple[float, ...]
    """(7,) mean of the goal pose."""
    goal_std: tuple[float, ...]
    """(7,) standard deviation of the goal pose."""
    action_mean: tuple[float, ...]
    """(8,) mean of the actions; 0 for the quaternion entries."""
    action_std: tuple[float, ...]
    """(8,) standard deviation of the actions; 1 for the quaternion entries."""

    def __post_init__(self) -> None:
        for name, width in _WIDTHS.items():
            if name == "morph" and len(self.morph_mean) in MORPH_DIMS:
                width = len(self.morph_mean)  # the links, or the links and the camera mount
            for suffix in ("_mean", "_std"):
                values = getattr(self, name + suffix)
                if len(values) != width or not np.all(np.isfinite(values)):
                    raise CheckpointError(
                        f"statistics {name}{suffix} must be {width} finite numbers, got {values!r}"
                    )
            if min(getattr(self, name + "_std")) <= 0:
                raise CheckpointError(f"statistics {name}_std must be > 0")

    @classmethod
    def from_arrays(
        cls,
        *,
        privileged: np.ndarray,
        morph: np.ndarray,
        goal: np.ndarray,
        action: np.ndarray,
        image_size: int,
    ) -> Statistics:
        """Statistics of `(N, width)` arrays of the dataset."""
        arrays = {"privileged": privileged, "morph": morph, "goal": goal, "action": action}
        for name, values in arrays.items():
            if not np.all(np.isfinite(values)):
                raise DatasetError(f"the dataset's {name} values contain NaN or inf")
        action_mean, action_std = _moments(action)
        quat = range(ACTION_QUAT.start, ACTION_QUAT.stop)
        action_mean = tuple(0.0 if i in quat else v for i, v in enumerate(action_mean))
        action_std = tuple(1.0 if i in quat else v for i, v in enumerate(action_std))
        privileged_mean, privileged_std = _moments(privileged)
        morph_mean, morph_std = _moments(morph)
        goal_mean, goal_std = _moments(goal)
        return cls(
            image_size=int(image_size),
            num_samples=len(action),
            privileged_mean=privileged_mean,
            privileged_std=privileged_std,
            morph_mean=morph_mean,
            morph_std=morph_std,
            goal_mean=goal_mean,
            goal_std=goal_std,
            action_mean=action_mean,
            action_std=action_std,
        )

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable dict."""
        return asdict(self)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Statistics:
        """Inverse of `to_dict`."""
        try:
            fields: dict[str, Any] = {
                k: tuple(v) if isinstance(v, list | tuple) else v for k, v in data.items()
            }
            return cls(**fields)
        except TypeError as err:
            raise CheckpointError(f"malformed statistics: {err}") from err

    def save(self, path: str | Path) -> None:
        """Write as JSON."""
        Path(path).write_text(json.dumps(self.to_dict(), indent=1))


class Normalizer(torch.nn.Module):
    """The statistics as tensors on the model's device; applies them to batches.

    Registered as buffers that are not saved in the state dict (the statistics travel as JSON).
    """

    def __init__(self, stats: Statistics) -> None:
        super().__init__()
        self.stats = stats
        for name in _WIDTHS:
            for suffix in ("_mean", "_std"):
                value = torch.tensor(getattr(stats, name + suffix), dtype=torch.float32)
                self.register_buffer(name + suffix, value, persistent=False)

    def _standardise(self, name: str, x: torch.Tensor) -> torch.Tensor:
        return (x - self.get_buffer(name + "_mean")) / self.get_buffer(name + "_std")

    def privileged(self, x: torch.Tensor) -> torch.Tensor:
        """(B, 42) → standardised (B, 42)."""
        return self._standardise("privileged", x)

    def morph(self, x: torch.Tensor) -> torch.Tensor:
        """(B, 7) [m] → standardised (B, 7)."""
        return self._standardise("morph", x)

    def goal(self, x: torch.Tensor) -> torch.Tensor:
        """(B, 7) → standardised (B, 7)."""
        return self._standardise("goal", x)

    def action(self, x: torch.Tensor) -> torch.Tensor:
        """(..., 8) env actions → the model's target space (quaternion untouched)."""
        return self._standardise("action", x)

    def unaction(self, x: torch.Tensor) -> torch.Tensor:
        """(..., 8) model outputs → env actions (quaternion untouched)."""
        return x * self.get_buffer("action_std") + self.get_buffer("action_mean")
