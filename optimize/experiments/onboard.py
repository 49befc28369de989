"""The onboard experiments' arms (``examples/exp_onboard_reach.py``, ``exp_onboard_manip.py``):
each trains one network per *arm*, the paper's PRISM with a few fields changed, from scratch at
its scale, and scores π_R and π_P on held-out episodes.

What the two scripts share is here: their common command line, the scale it names, their run and
result folders, an arm's PRISM configuration and DAgger rounds, and the json record of a result.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import tyro

from optimize.evaluate import HELD_OUT_SEED
from optimize.experiments.scale import Scale

if TYPE_CHECKING:
    from optimize.app.dagger import DaggerConfig
    from prism import PRISMConfig

#: An arm's keys that choose its data, its start or its DAgger rounds, not its training.
DATA_KEYS = (
    "collect",
    "perturb",
    "perturb_frames",
    "perturb_tasks",
    "perturb_labels",
    "start",
    "dagger",
)


@dataclasses.dataclass(frozen=True)
class OnboardArgs:
    """The command line's options of both scripts; each script's ``Args`` adds its own."""

    seeds: Annotated[tuple[int, ...], tyro.conf.arg(help="training seeds")] = (0,)
    eval_seed: Annotated[int, tyro.conf.arg(help="first held-out episode seed")] = HELD_OUT_SEED
    workers: Annotated[int, tyro.conf.arg(help="collection and evaluation processes")] = 2


def chosen_scale(
    scale: Scale, eval_seed: int, workers: int, image_size: int | None = None
) -> Scale:
    """``scale`` as a script's command line sets it: final evaluations from ``eval_seed``
    (:meth:`Scale.eval_config`), ``workers`` collection and evaluation processes and, where given,
    onboard images of ``image_size`` [px]."""
    collect: dict[str, Any] = {"workers": workers}
    if image_size is not None:
        collect["image_size"] = image_size
    return dataclasses.replace(scale, eval_seed=eval_seed).resized(collect=collect)


def run_folders(runs: Path | None, experiment: str, folder: str) -> tuple[Path, Path]:
    """A script's run folder and result folder: ``<runs>/<folder>`` and ``<runs>/results`` for
    ``--runs``, else ``runs/<experiment>/<folder>`` and ``docs/results``."""
    if runs is None:
        return Path("runs") / experiment / folder, Path("docs/results")
    return runs / folder, runs / "results"


def arm_config(fields: Mapping[str, Any], scale: Scale, seed: int, out: Path) -> PRISMConfig:
    """The PRISM run of an arm at ``scale`` for training seed ``seed`` in ``out`` (resumed).

    Args:
        fields: the arm: PRISMConfig fields over the paper's PRISM (its defaults), ``model`` and
            ``augment`` as dicts of theirs; ``steps_factor`` times the scale's steps (or its own
            ``steps``); ``snapshots``: weights kept at that many steps along the training
            (``PRISMConfig.snapshot_every``). The keys of :data:`DATA_KEYS` are not the training's.
        scale: its preset's ``train.steps`` and ``train.batch_size`` are the arm's.
        seed, out: the run's training seed and folder.
    """
    from prism import AugmentConfig, ModelConfig, PRISMConfig

    own = {k: v for k, v in fields.items() if k not in DATA_KEYS}
    factor = own.pop("steps_factor", 1)
    steps = own.pop("steps", scale.preset.train.steps * factor)
    snapshots = own.pop("snapshots", 0)
    return PRISMConfig(
        out=out,
        steps=steps,
        batch_size=scale.preset.train.batch_size,
        seed=seed,
        snapshot_every=steps // snapshots if snapshots else 0,
        model=ModelConfig(**own.pop("model", {})),
        augment=AugmentConfig(**own.pop("augment", {})),
        progress=False,
        resume=True,
        **own,
    )


def dagger_rounds(cfg: DaggerConfig) -> tuple[Path, float]:
    """The DAgger rounds of ``cfg``, run or resumed: the last round's policy, and the rounds' cost
    [s] as recorded on disk (the rollout units' wall shared among the workers, plus each round's
    training time)."""
    from optimize.app.dagger import dagger, dagger_cost

    policies = dagger(cfg)
    return policies[-1], dagger_cost(policies, cfg.workers)


def result_payload(
    experiment: str,
    scale: Scale,
    sizes: Mapping[str, Any],
    rows: Sequence[dict[str, Any]],
    started: float,
    **extra: Any,
) -> dict[str, Any]:
    """A result's json: the experiment; the scale (its preset's demonstrations a task, steps,
    batch and image side, its evaluation episodes, then the script's ``sizes``); the first
    evaluation seed; ``extra``; the wall [min] since ``started`` (``time.perf_counter``); when it
    was written; and the ``rows``."""
    preset = scale.preset
    return {
        "experiment": experiment,
        "scale": {
            "episodes": preset.collect.episodes,
            "steps": preset.train.steps,
            "batch_size": preset.train.batch_size,
            "image_size": preset.collect.image_size,
            "eval_episodes": scale.eval_episodes,
            **sizes,
            "name": scale.name,
        },
        "eval_seed": scale.eval_seed,
        **extra,
        "wall_min": (time.perf_counter() - started) / 60,
        "written": time.strftime("%Y-%m-%d %H:%M"),
        "rows": list(rows),
    }
