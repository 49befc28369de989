"""The morphology: seven link-length deltas added to the human-expert design."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from typing import Any, Union

import numpy as np

from morphgym.constants import BASE_LENGTHS, DELTA_RANGES, LINKS
from morphgym.errors import MorphologyError

MorphLike = Union["Morphology", Sequence[float], np.ndarray, Mapping[str, float]]


def _range_text(link: str) -> str:
    lo, hi = DELTA_RANGES[link]
    return f"[{lo:g}, {hi:g}] m"


@dataclasses.dataclass(frozen=True)
class Morphology:
    """A robot design: the delta [m] added to each link of the human-expert design.

    All zeros is the human-expert design. Every field must lie in its range of ``DELTA_RANGES``
    (inclusive); anything else raises ``MorphologyError`` (a ``ValueError``) naming the link and range.
    The constructor takes the deltas by link name; :meth:`from_any` builds one from a sequence of
    seven numbers (link order), a dict by link name or another Morphology.
    """

    torso: float = 0.0
    shoulder: float = 0.0
    bicep: float = 0.0
    elbow: float = 0.0
    forearm: float = 0.0
    wrist: float = 0.0
    gripper: float = 0.0

    def __post_init__(self) -> None:
        for link in LINKS:
            raw = getattr(self, link)
            try:
                value = float(raw)
            except (TypeError, ValueError):
                # Morphology([0.1] * 7) lands the whole design in the first field, torso.
                design = isinstance(raw, (Morphology, Mapping, Sequence, np.ndarray))
                if design and not isinstance(raw, (str, bytes)):
                    raise MorphologyError(
                        "Morphology(...) takes one delta [m] per link as a keyword (e.g. "
                        f"Morphology(bicep=0.2)), got {link}={raw!r}; for a sequence of "
                        f"{len(LINKS)} numbers, a dict or another Morphology use "
                        "Morphology.from_any(...)"
                    ) from None
                raise MorphologyError(
                    f"{link} delta must be a number in {_range_text(link)}, got {raw!r}"
                ) from None
            lo, hi = DELTA_RANGES[link]
            if not math.isfinite(value) or not lo <= value <= hi:
                raise MorphologyError(
                    f"{link} delta {value!r} is outside its range {_range_text(link)}"
                )
            object.__setattr__(self, link, value)

    @classmethod
    def human(cls) -> Morphology:
        """The human-expert design (all deltas zero)."""
        return cls()

    @classmethod
    def minimum(cls) -> Morphology:
        """Every link at the low end of its range."""
        return cls(**{k: DELTA_RANGES[k][0] for k in LINKS})

    @classmethod
    def maximum(cls) -> Morphology:
        """Every link at the high end of its range."""
        return cls(**{k: DELTA_RANGES[k][1] for k in LINKS})

    @classmethod
    def sample(cls, rng: np.random.Generator) -> Morphology:
        """Draws every delta uniformly from its range."""
        return cls(**{k: float(rng.uniform(*DELTA_RANGES[k])) for k in LINKS})

    @classmethod
    def from_any(cls, value: MorphLike) -> Morphology:
        """Builds from a Morphology, a sequence of 7 numbers (link order) or a dict by link name."""
        if isinstance(value, Morphology):
            return value
        if isinstance(value, Mapping):
            unknown = sorted(set(value) - set(LINKS))
            if unknown:
                raise MorphologyError(
                    f"unknown link name(s) {unknown}; valid links are {list(LINKS)}"
                )
            return cls(**{k: value[k] for k in value})
        if isinstance(value, (str, bytes)):
            raise MorphologyError(
                f"cannot build a Morphology from the string {value!r}; pass 7 numbers "
                f"(order {list(LINKS)}) or a dict by link name"
            )
        try:
            values = [v for v in np.asarray(value, dtype=object).reshape(-1)]
        except Exception:
            raise MorphologyError(
                f"cannot build a Morphology from {value!r}; expected 7 numbers or a dict"
            ) from None
        if np.ndim(value) != 1 or len(values) != len(LINKS):
            raise MorphologyError(
                f"a morphology needs {len(LINKS)} deltas (order {list(LINKS)}), "
                f"got shape {np.shape(value)}"
            )
        return cls(*values)

    def to_array(self) -> np.ndarray:
        """The deltas as a float64 array (7,) in link order [m]."""
        return np.array([getattr(self, k) for k in LINKS], dtype=np.float64)

    def to_dict(self) -> dict[str, float]:
        """The deltas by link name [m]."""
        return {k: getattr(self, k) for k in LINKS}

    def lengths(self) -> dict[str, float]:
        """Absolute link lengths of this design [m]."""
        return {k: BASE_LENGTHS[k] + getattr(self, k) for k in LINKS}

    def replace(self, **changes: Any) -> Morphology:
        """A copy with some deltas changed."""
        return dataclasses.replace(self, **changes)
