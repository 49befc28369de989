"""What a search varies (``magic optimize --design``): the links, the camera mount, or both.

``links`` is the paper's search, the seven link deltas with today's camera; ``camera`` (beyond the
paper) moves only the onboard camera's mount (``camera_forward``, ``camera_height``,
``camera_pitch``) on the human design's links; ``both`` searches all ten. A trial's parameters are
the varied variables' deltas, so ``Morphology.from_any(trial.params)`` is its design.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from morphgym.constants import CAMERA_OFFSET, CAMERA_PARAMS, CAMERA_PITCH, CAMERA_RANGES, LINKS
from morphgym.morphology import RANGES
from optimize.errors import SearchError

if TYPE_CHECKING:
    import optuna

Design = Literal["links", "camera", "both"]
DESIGNS: tuple[str, ...] = ("links", "camera", "both")


def design_names(design: str) -> tuple[str, ...]:
    """The design variables a ``design`` search varies, in ``DESIGN_VARIABLES`` order."""
    names = {"links": LINKS, "camera": CAMERA_PARAMS, "both": (*LINKS, *CAMERA_PARAMS)}
    if design not in names:
        raise ValueError(f"design {design!r} is not one of {list(DESIGNS)}")
    return names[design]


def suggest(trial: optuna.Trial, design: str) -> dict[str, float]:
    """The trial's deltas of the varied variables, drawn from their ranges."""
    return {name: trial.suggest_float(name, *RANGES[name]) for name in design_names(design)}


def baseline(design: str) -> dict[str, float]:
    """The human design (and today's mount) as a trial's parameters: every varied delta zero."""
    return dict.fromkeys(design_names(design), 0.0)


def needs_camera(morph: Any, policy: Any = None) -> bool:
    """Whether an env for ``morph`` (a Morphology, or its 7 or 10 numbers) and ``policy`` (a
    loaded ``prism.Policy`` or None) must hold the camera mount in its morph observation: the
    design moved the camera, or the policy was trained on designs with the mount."""
    moved = len(morph) > len(LINKS) if isinstance(morph, tuple) else not morph.default_camera
    return moved or (policy is not None and len(policy.stats.morph_mean) > len(LINKS))


def camera_table(top: list[Any], design: str = "links") -> list[str]:
    """The onboard camera's mount of each design (``top``: rows with ``name`` and ``morph``),
    its deltas and where that puts the camera on the head, as markdown lines after a blank one;
    none for a links-only search whose designs all keep today's mount."""
    if design == "links" and all(d.morph.default_camera for d in top):
        return []
    lines = [
        "",
        "## Camera mount",
        "",
        "| variable | range | human | " + " | ".join(f"{d.name} Δ" for d in top) + " |",
        "|---|---|---|" + "---|" * len(top),
    ]
    for k in CAMERA_PARAMS:
        lo, hi = CAMERA_RANGES[k]
        unit = "rad" if k == "camera_pitch" else "m"
        cols = " | ".join(f"{getattr(d.morph, k):+.3f}" for d in top)
        lines.append(f"| {k} [{unit}] | {lo:+.2f} … {hi:+.2f} | 0 | {cols} |")
    poses = ", ".join(
        f"{d.name}: {CAMERA_OFFSET[0] + d.morph.camera_forward:.3f} m forward, "
        f"{CAMERA_OFFSET[2] + d.morph.camera_height:+.3f} m up, "
        f"{np.degrees(CAMERA_PITCH + d.morph.camera_pitch):.1f}° down"
        for d in top
    )
    return [*lines, "", f"On the head (human: 0.070 m forward, +0.000 m up, 50.0° down): {poses}."]


def check_policy_design(policy: Any, design: str) -> None:
    """Refuses a search over the camera mount (``design`` camera or both) with a ``policy`` (a
    PRISM run folder or checkpoint, or an ensemble's folder) trained on today's mount alone: its
    morph observation holds the seven links, so every trial would fail on the env's ten. Checked
    before the study opens.

    Raises:
        SearchError: the policy's morph observation is seven wide and ``design`` moves the camera.
    """
    if design == "links" or policy is None:
        return
    from prism import load_acting

    width = len(load_acting(policy).stats.morph_mean)
    if width <= len(LINKS):
        raise SearchError(
            f"--design {design} moves the camera, but the policy {str(policy)!r} was trained on "
            f"today's mount alone (a {width}-wide morph observation, links only); search "
            "--design links with it, or train on data collected with --camera-design"
        )
