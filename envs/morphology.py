"""The morphology: seven link-length deltas added to the human-expert design, and (beyond the paper)
three deltas of the onboard camera's mount."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from typing import Any, Union

import numpy as np

from morphgym.constants import (
    BASE_LENGTHS,
    CAMERA_PARAMS,
    CAMERA_RANGES,
    CAMERA_UNITS,
    DELTA_RANGES,
    LINKS,
)
from morphgym.errors import MorphologyError

MorphLike = Union["Morphology", Sequence[float], np.ndarray, Mapping[str, float]]


#: Every design variable's range: the links' [m], then the camera mount's.
RANGES: dict[str, tuple[float, float]] = {**DELTA_RANGES, **CAMERA_RANGES}
#: Every design variable in order: the seven links, then the camera mount's three.
DESIGN_VARIABLES: tuple[str, ...] = (*LINKS, *CAMERA_PARAMS)


def _range_text(name: str) -> str:
    lo, hi = RANGES[name]
    return f"[{lo:g}, {hi:g}] {CAMERA_UNITS.get(name, 'm')}"


@dataclasses.dataclass(frozen=True)
class Morphology:
    """A robot design: the delta [m] added to each link of the human-expert design.

    All zeros is the human-expert design. Every field must lie in its range of ``DELTA_RANGES``
    (inclusive); anything else raises ``MorphologyError`` (a ``ValueError``) naming the link and range.
    The constructor takes the deltas by link name; :meth:`from_any` builds one from a sequence of
    seven numbers (link order), a dict by link name or another Morphology.

    Beyond the paper, the onboard camera's mount is part of the design too: ``camera_forward`` and
    ``camera_height`` move it in the head's frame [m], ``camera_pitch`` tilts it further down [rad]
    (ranges ``CAMERA_RANGES``, docs/robot.md). They default to 0, today's mount, and every
    link-only API is unchanged by them: :meth:`to_array` and :meth:`to_dict` hold the seven links;
    :meth:`design_array` and :meth:`design_dict` the camera as well; :meth:`from_any` also takes ten
    numbers or a dict with camera keys.
    """

    torso: float = 0.0
    shoulder: float = 0.0
    bicep: float = 0.0
    elbow: float = 0.0
    forearm: float = 0.0
    wrist: float = 0.0
    gripper: float = 0.0
    camera_forward: float = 0.0
    camera_height: float = 0.0
    camera_pitch: float = 0.0

    def __post_init__(self) -> None:
        for link in DESIGN_VARIABLES:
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
            lo, hi = RANGES[link]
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
    def sample(cls, rng: np.random.Generator, camera: bool = False) -> Morphology:
        """Draws every link delta uniformly from its range, and with ``camera`` the camera mount's
        too (after the links, so that the links are the same draws as without)."""
        links = {k: float(rng.uniform(*DELTA_RANGES[k])) for k in LINKS}
        mount = {k: float(rng.uniform(*CAMERA_RANGES[k])) for k in CAMERA_PARAMS} if camera else {}
        return cls(**links, **mount)

    @classmethod
    def from_any(cls, value: MorphLike) -> Morphology:
        """Builds from a Morphology, a sequence of 7 numbers (link order) or a dict by link name."""
        if isinstance(value, Morphology):
            return value
        if isinstance(value, Mapping):
            unknown = sorted(set(value) - set(DESIGN_VARIABLES))
            if unknown:
                raise MorphologyError(
                    f"unknown link name(s) {unknown}; valid links are {list(LINKS)} "
                    f"(and the camera mount's {list(CAMERA_PARAMS)})"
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
        if np.ndim(value) != 1 or len(values) not in (len(LINKS), len(DESIGN_VARIABLES)):
            raise MorphologyError(
                f"a morphology needs {len(LINKS)} deltas (order {list(LINKS)}) or "
                f"{len(DESIGN_VARIABLES)} with the camera mount's (then {list(CAMERA_PARAMS)}), "
                f"got shape {np.shape(value)}"
            )
        return cls(*values)

    def to_array(self) -> np.ndarray:
        """The deltas as a float64 array (7,) in link order [m]."""
        return np.array([getattr(self, k) for k in LINKS], dtype=np.float64)

    def to_dict(self) -> dict[str, float]:
        """The deltas by link name [m]."""
        return {k: getattr(self, k) for k in LINKS}

    @property
    def default_camera(self) -> bool:
        """Whether the camera sits on today's mount (every camera delta zero)."""
        return all(getattr(self, k) == 0.0 for k in CAMERA_PARAMS)

    def design_array(self) -> np.ndarray:
        """Links and camera mount as a float64 array (10,) in ``DESIGN_VARIABLES`` order."""
        return np.array([getattr(self, k) for k in DESIGN_VARIABLES], dtype=np.float64)

    def design_dict(self) -> dict[str, float]:
        """Links and camera mount by name (the camera's only where it is not today's mount)."""
        mount = {} if self.default_camera else {k: getattr(self, k) for k in CAMERA_PARAMS}
        return self.to_dict() | mount

    def lengths(self) -> dict[str, float]:
        """Absolute link lengths of this design [m]."""
        return {k: BASE_LENGTHS[k] + getattr(self, k) for k in LINKS}

    def replace(self, **changes: Any) -> Morphology:
        """A copy with some deltas changed."""
        return dataclasses.replace(self, **changes)
