"""Many designs of one task in one MuJoCo Warp model: every world its own morphology.

Every design of a task compiles to the same kinematic tree (the generator keeps it: the same bodies,
joints, geoms and sites, only their sizes and placements change), so one ``mujoco_warp.Model`` holds
them all. The fields that differ between designs (``body_pos``, ``geom_size``, inertias, the
actuators' gains and ~15 more, and the onboard camera's mount: ``cam_pos``, ``cam_quat``,
``cam_pos0``, ``cam_poscom0``, ``cam_mat0``; :func:`design_fields`) get one row per world
(``put_model(..., batch_sizes=...)``); every other field is shared. A world changes design by
rewriting its rows, with no recompilation. The camera's intrinsics (``cam_fovy``, the ray caster's
precomputed rays) are not part of a design and stay shared.

The warp renderer casts rays at geoms and does not draw sites, so the warp models carry the reach
goal's marker (a sphere and an axis bar, sites in the C scene) as visual-only geoms as well
(:func:`build_warp_model`); nothing else differs from :func:`morphgym.mjcf.build_model`.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Sequence

import mujoco
import numpy as np

from morphgym.constants import CAMERA_PARAMS, CAMERA_RANGES
from morphgym.errors import EnvConfigError
from morphgym.mjcf import _check_task, _spec
from morphgym.morphology import Morphology
from morphgym.warp._import import mjw, wp

#: Model fields that differ between designs but that nothing in this scene reads on the warp side:
#: ``bvh_aabb`` bounds the mesh/SDF collision BVHs, and the scene has no mesh or SDF geoms.
UNUSED_BY_SCENE: frozenset[str] = frozenset({"bvh_aabb"})
#: Model fields that MuJoCo Warp has no counterpart of (``dof_M0``: the C compiler's inertia at
#: qpos0, used by ``mj_setConst``): they differ between designs and are irrelevant to the device.
_HOST_ONLY: frozenset[str] = frozenset({"dof_M0"})


@functools.lru_cache(maxsize=256)
def build_warp_model(morph: Morphology, task: str) -> mujoco.MjModel:
    """The design's compiled scene for the warp backend: :func:`morphgym.mjcf.build_model`'s
    scene plus the goal marker's sites repeated as visual geoms (reach), so that the ray-cast
    renderer draws them. Cached; treat as read-only."""
    spec = _spec(morph, _check_task(task))
    goal = spec.body("goal") if task == "reach" else None
    if goal is not None:
        for site in list(goal.sites):
            goal.add_geom(
                name=f"{site.name}_marker",
                type=site.type,
                size=site.size,
                pos=site.pos,
                quat=site.quat,
                fromto=site.fromto,
                rgba=site.rgba,
                contype=0,
                conaffinity=0,
                group=0,
            )
    # Through XML as build_model compiles: the XML's rounding is part of every design's numbers.
    return mujoco.MjModel.from_xml_string(spec.to_xml())


def _batched_field_names() -> frozenset[str]:
    """The ``mujoco_warp.Model`` fields that ``put_model`` can give one row per world."""
    from mujoco_warp._src import types, warp_util

    return frozenset(
        f.name
        for f in dataclasses.fields(types.Model)
        if warp_util.is_array_spec(f.type) and getattr(f.type, "shape", ())[:1] == ("*",)
    )


def _array_fields(model: mujoco.MjModel) -> dict[str, np.ndarray]:
    out = {}
    for name in dir(model):
        if name.startswith("_"):
            continue
        try:
            value = getattr(model, name)
        except Exception:
            continue
        if isinstance(value, np.ndarray):
            out[name] = value
    return out


def differing_fields(reference: mujoco.MjModel, other: mujoco.MjModel) -> set[str]:
    """Names of the array fields of two compiled models that differ (in shape or value)."""
    a, b = _array_fields(reference), _array_fields(other)
    return {n for n in a if n in b and (a[n].shape != b[n].shape or not np.array_equal(a[n], b[n]))}


@functools.cache
def design_fields(task: str) -> tuple[str, ...]:
    """The model fields that designs of ``task`` differ in, each batched per world.

    Found by comparing the human design with the smallest, the largest, the human links with the
    camera mount at either end of its ranges, and four seeded random designs of links and mount
    (since 2026-12-21: the mount is part of the design); :meth:`DesignBatch.set_designs` checks
    every new design against it, so a design that changed a field outside it (a generator change)
    is refused, not silently mis-simulated.
    """
    reference = build_warp_model(Morphology.human(), task)
    rng = np.random.default_rng(0)
    mounts = [Morphology(**{k: CAMERA_RANGES[k][end] for k in CAMERA_PARAMS}) for end in (0, 1)]
    probes = [Morphology.minimum(), Morphology.maximum(), *mounts] + [
        Morphology.sample(rng, camera=True) for _ in range(4)
    ]
    names: set[str] = set()
    for m in probes:
        names |= differing_fields(reference, build_warp_model(m, task))
    names -= UNUSED_BY_SCENE | _HOST_ONLY
    unbatchable = sorted(names - _batched_field_names())
    if unbatchable:
        raise EnvConfigError(
            f"designs of task {task!r} differ in model fields {unbatchable}, which MuJoCo Warp "
            "cannot batch per world; the warp backend cannot hold them in one model"
        )
    return tuple(sorted(names))


class DesignBatch:
    """One ``mujoco_warp.Model`` of ``nworld`` worlds of one task, each with its own design.

    Args:
        task: one of ``reach, pick, place, close``.
        nworld: number of worlds.
        device: warp device (``"cpu"``, ``"cuda:0"``); ``None`` is warp's default.

    Attributes:
        model: the device model; per-world fields have a leading ``nworld`` dimension.
        designs: each world's :class:`~morphgym.Morphology` (the human design at first).
    """

    def __init__(self, task: str, nworld: int, device: str | None = None) -> None:
        if isinstance(nworld, bool) or not isinstance(nworld, (int, np.integer)) or nworld < 1:
            raise EnvConfigError(f"nworld must be a positive int, got {nworld!r}")
        self.task = _check_task(task)
        self.nworld = int(nworld)
        self.device = device
        self.fields = design_fields(self.task)
        human = Morphology.human()
        self.template = build_warp_model(human, self.task)
        with wp.ScopedDevice(device):
            self.model = mjw.put_model(
                self.template, batch_sizes=dict.fromkeys(self.fields, self.nworld)
            )
        # Host copies of the per-world rows, in the device arrays' shapes; uploaded after edits.
        self._rows = {
            f: np.repeat(getattr(self.model, f).numpy()[:1], self.nworld, axis=0)
            for f in self.fields
        }
        self.designs: list[Morphology] = [human] * self.nworld
        self._checked: set[Morphology] = {human}

    def _check(self, morph: Morphology, model: mujoco.MjModel) -> None:
        if morph in self._checked:
            return
        extra = differing_fields(self.template, model) - set(self.fields)
        extra -= UNUSED_BY_SCENE | _HOST_ONLY
        if extra:
            raise EnvConfigError(
                f"design {morph.design_dict()} differs from the human design in model fields "
                f"{sorted(extra)}, which the warp batch shares between worlds"
            )
        self._checked.add(morph)

    def set_designs(self, worlds: Sequence[int], morphs: Sequence[Morphology]) -> None:
        """Gives each of ``worlds`` its design (one upload per field for all of them)."""
        if len(worlds) != len(morphs):
            raise EnvConfigError(f"{len(worlds)} worlds but {len(morphs)} designs")
        changed = False
        for w, morph in zip(worlds, morphs, strict=True):
            if not 0 <= int(w) < self.nworld:
                raise EnvConfigError(f"world {w} is outside [0, {self.nworld})")
            if morph == self.designs[w]:
                continue
            model = build_warp_model(morph, self.task)
            self._check(morph, model)
            for f in self.fields:
                self._rows[f][w] = np.asarray(getattr(model, f)).reshape(self._rows[f].shape[1:])
            self.designs[w] = morph
            changed = True
        if changed:
            for f in self.fields:
                getattr(self.model, f).assign(self._rows[f])
