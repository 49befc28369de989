"""``magic run``'s configuration: a :class:`RunConfig` of four stage settings, and its presets.

Each stage reads its own frozen settings (``cfg.collect``, ``cfg.train``, ``cfg.search``,
``cfg.report``); tyro makes the command line from them, one flag per field under the stage's name
(``magic run --search.budget 30 --train.steps 8000``). The flat names of before the nesting stay
aliases (``--budget 30 --train-steps 8000``) and keys of a JSON config file (:meth:`RunConfig.updated`).

:data:`PRESETS` holds every scale in one place: ``magic run --config NAME`` and the experiments'
scales (``optimize.experiments.SCALES``) start from them.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Annotated, Any, Literal

from morphgym import TASKS
from optimize.app.flags import flag, split_fields
from optimize.errors import OptimizeError


class RunError(OptimizeError):
    """A bad ``magic run`` config (preset, file or field), or a stage that could not finish."""


@dataclasses.dataclass(frozen=True)
class CollectSettings:
    """Algorithm 1's demonstrations (magic collect) and their perturbed frames (magic perturb)."""

    tasks: Annotated[tuple[str, ...], flag("tasks to collect and train on", "tasks")] = ("reach",)
    episodes: Annotated[int, flag("successful demonstrations per task", "episodes")] = 1000
    morph: Annotated[str, flag("designs of the collection: random (Alg. 1)", "morph")] = "random"
    perturb_frames: Annotated[
        int,
        flag(
            "expert-labelled states near each demonstration of the perturb tasks (magic perturb; "
            "beyond the paper, docs/collection.md); 0 = none, as the paper",
            "perturb_frames",
        ),
    ] = 32
    perturb_tasks: Annotated[
        tuple[str, ...],
        flag(
            "tasks whose demonstrations get perturbed frames (of --collect.tasks)", "perturb_tasks"
        ),
    ] = TASKS  # π_R manipulation 0.05 -> 0.16 / 0.29 with them (docs/results.md, 2026-12-17)
    perturb_labels: Annotated[
        Literal["nearest", "next"],
        flag(
            "phase of a perturbed manipulation frame's label: the nearest recorded state's, capped "
            "at the last drawn phase (nearest), or the phase after it where the hand reached "
            "that phase's waypoint (next; morphgym.perturb)"
        ),
    ] = "nearest"
    insert_tol: Annotated[
        float | None,
        flag(
            "place expert: how near the insertion point the hand comes before it releases [m]; "
            "default morphgym.experts.place.INSERT_TOL (0.03 lets go sooner: π_P places, π_R "
            "measured lower)"
        ),
    ] = None
    image_size: Annotated[
        int, flag("onboard image side [px] of the data and the search (paper: 150)", "image_size")
    ] = 64
    workers: Annotated[int, flag("collection and perturbation workers", "workers")] = 2
    backend: Annotated[Literal["process", "ray"], flag("collection backend", "backend")] = "process"
    ray_address: Annotated[str | None, flag("Ray cluster; default local", "ray_address")] = None

    def __post_init__(self) -> None:
        unknown = [t for t in self.tasks if t not in TASKS]
        if unknown or not self.tasks:
            raise RunError(f"tasks {list(self.tasks)} must be a non-empty subset of {list(TASKS)}")
        if self.perturb_frames < 0:
            raise RunError(f"perturb_frames must be >= 0, got {self.perturb_frames}")
        if any(t not in TASKS for t in self.perturb_tasks):
            raise RunError(f"perturb_tasks {list(self.perturb_tasks)} must be a subset of {TASKS}")


@dataclasses.dataclass(frozen=True)
class TrainSettings:
    """PRISM's training (magic train) on every folder the collection wrote."""

    steps: Annotated[int, flag("PRISM optimiser steps", "train_steps")] = 4000
    batch_size: Annotated[int, flag("PRISM batch size", "batch_size")] = 64
    image_encoder: Annotated[
        Literal["small", "wide", "keypoint"], flag("encoder R", "image_encoder")
    ] = "small"
    device: Annotated[str, flag("training device: auto, cpu, cuda", "device")] = "auto"
    rotation_action: Annotated[
        Literal["delta", "target"],
        flag(
            "what π's quaternion is: target (a world-frame orientation; beyond the paper, "
            "docs/prism.md) or delta (the paper's per-step turn)",
            "rotation_action",
        ),
    ] = "target"


@dataclasses.dataclass(frozen=True)
class EvalSettings:
    """How the search runs a design's episodes (``optimize.evaluate.EvalConfig``'s settings that a
    run chooses: its image side is the collection's, its mode, episodes and seed the search's)."""

    workers: Annotated[int, flag("evaluator workers per design")] = 1
    envs_per_worker: Annotated[int, flag("envs stepped together per worker")] = 8
    backend: Annotated[Literal["process", "ray"], flag("evaluator workers: processes or Ray")] = (
        "process"
    )
    precision: Annotated[
        Literal["float32", "bfloat16"], flag("the policy's image convolutions")
    ] = "float32"


@dataclasses.dataclass(frozen=True)
class SearchSettings:
    """The morphology search (magic optimize) with the trained policy as the surrogate."""

    task: Annotated[
        Literal["reach", "manipulation", "all"], flag("tasks of the objective", "search_task")
    ] = "reach"
    objective: Annotated[
        Literal["onboard", "privileged"], flag("π_R (paper) or π_P", "objective")
    ] = "onboard"
    score: Annotated[
        Literal["success", "timed"],
        flag("success rate (paper) or timed: averaged over every step budget"),
    ] = "success"
    sampler: Annotated[Literal["tpe", "gp", "cmaes", "random"], flag("sampler", "sampler")] = "tpe"
    budget: Annotated[int, flag("designs evaluated", "budget")] = 12
    parallel: Annotated[int, flag("designs evaluated at once", "parallel")] = 2
    episodes: Annotated[int, flag("episodes per design and task", "search_episodes")] = 16
    top_k: Annotated[int, flag("best designs re-evaluated", "top_k")] = 2
    top_k_episodes: Annotated[int, flag("episodes of the re-evaluation", "top_k_episodes")] = 32
    storage: Annotated[str | None, flag("Optuna storage URL", "storage")] = None
    pruner: Annotated[
        Literal["none", "halving", "hyperband"], flag("stop poor designs early (optimize.pruning)")
    ] = "none"
    min_resource: Annotated[int, flag("episodes per task of a pruner's first rung")] = 4
    reduction_factor: Annotated[int, flag("a pruner's η: rungs grow by it, 1/η go on")] = 4
    eval: EvalSettings = dataclasses.field(default_factory=EvalSettings)


@dataclasses.dataclass(frozen=True)
class ReportSettings:
    """The report of the search (magic report): its table and videos."""

    top_k: Annotated[int, flag("best designs in the report's table")] = 3
    videos: Annotated[bool, flag("write a rollout video of each design")] = True
    video_steps: Annotated[int, flag("most env steps per task in a video")] = 200

    def __post_init__(self) -> None:
        for name in ("top_k", "video_steps"):
            if getattr(self, name) < 1:
                raise RunError(f"report.{name} must be >= 1, got {getattr(self, name)}")


@dataclasses.dataclass(frozen=True)
class RunConfig:
    """One end-to-end run: its folder, its seed and each stage's settings; the presets differ only
    in these numbers."""

    out: Annotated[Path, flag("run folder")] = Path("runs/quick")
    seed: Annotated[int, flag("seed of every stage")] = 0
    collect: CollectSettings = dataclasses.field(default_factory=CollectSettings)
    train: TrainSettings = dataclasses.field(default_factory=TrainSettings)
    search: SearchSettings = dataclasses.field(default_factory=SearchSettings)
    report: ReportSettings = dataclasses.field(default_factory=ReportSettings)

    def updated(self, **fields: Any) -> RunConfig:
        """This config with ``fields`` replaced: ``out`` or ``seed``, a stage's dict
        (``search={"budget": 30}``) or a flat name of before the nesting (``budget=30``), as a
        JSON config file has them; lists become tuples.

        Raises:
            RunError: a name that is none of these (``unknown fields [...]``), or a bad value.
        """
        top = {f.name for f in dataclasses.fields(self)} - set(_STAGES)
        direct, stages, unknown = split_fields(fields, top, _STAGES)
        if unknown:
            raise RunError(f"unknown fields {sorted(unknown)}")
        if "out" in direct:
            direct["out"] = Path(direct["out"])
        for stage, values in stages.items():
            settings = getattr(self, stage)
            plain = {k: _plain(getattr(settings, k), v) for k, v in values.items()}
            direct[stage] = dataclasses.replace(settings, **plain)
        return dataclasses.replace(self, **direct)


def _plain(current: Any, value: Any) -> Any:
    """``value`` as a field that now holds ``current``: a list a tuple, a dict over a nested
    settings dataclass (``search.eval``) that dataclass with those fields replaced."""
    if dataclasses.is_dataclass(current) and isinstance(value, dict):
        known = {f.name for f in dataclasses.fields(current)}
        if unknown := sorted(set(value) - known):
            raise RunError(f"unknown fields {unknown} in {type(current).__name__}")
        return dataclasses.replace(current, **value)  # type: ignore[type-var]
    return tuple(value) if isinstance(value, list) else value


#: The stages' settings, by their field of :class:`RunConfig`.
_STAGES: dict[str, type] = {
    "collect": CollectSettings,
    "train": TrainSettings,
    "search": SearchSettings,
    "report": ReportSettings,
}
