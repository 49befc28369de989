"""``magic run``'s configuration: a :class:`RunConfig` that *holds* each stage's own config.

The run folder, the seed and the tasks are the run's; each stage is configured by the config its
own command takes (``magic collect``'s :class:`~morphgym.collect.CollectConfig`, ``magic
perturb``'s :class:`~morphgym.perturb.PerturbConfig`, ``magic train``'s
:class:`~prism.PRISMConfig`, ``magic optimize``'s :class:`~optimize.search.SearchConfig`, ``magic
report``'s :class:`~optimize.report.ReportConfig`), so a new option of a stage is an option of the
run at once: tyro makes ``magic run --collect.episodes 200 --train.model.image-encoder wide
--search.eval.workers 2`` from this one tree. The presets are values of it
(``optimize.app.presets``).

A few fields of the stage configs say where a stage reads and writes and which seed it uses; the
run sets them from its own (:data:`RUN_OWNED`: ``collect.out`` is ``<out>/data/<task>``, …) and
the ``*_config`` methods below are the one place that does. Giving one of them is an error that
names the run's field to set instead.
"""

from __future__ import annotations

import dataclasses
import typing
from pathlib import Path
from typing import Annotated, Any

import tyro

from morphgym import TASKS
from morphgym.collect import CollectConfig
from morphgym.perturb import PerturbConfig
from optimize.errors import OptimizeError
from optimize.evaluate import EvalConfig
from optimize.report import ReportConfig
from optimize.search import SearchConfig
from prism.config import PRISMConfig


class RunError(OptimizeError):
    """A bad ``magic run`` config (preset, file or field), or a stage that could not finish."""


#: The stage configs' fields the run sets (stage → field → what the run sets it to).
RUN_OWNED: dict[str, dict[str, str]] = {
    "collect": {"task": "each of --tasks", "out": "<out>/data/<task>", "seed": "--seed"},
    "perturb": {
        "data": "<out>/data/<task>",
        "out": "<out>/data/<task>-perturbed",
        "seed": "--seed",
        "workers": "--collect.workers",
    },
    "train": {"out": "<out>/policy", "seed": "--seed", "resume": "a checkpoint in <out>/policy"},
    "search": {"policy": "<out>/policy", "out": "<out>/search", "seed": "--seed"},
    "report": {
        "search_dir": "<out>/search",
        "out": "<out>/report",
        "storage": "--search.storage",
        "policy": "the search's",
        "objective": "the search's",
    },
}


def _collect() -> CollectConfig:
    # task "place": the held config stands for every task of the run, and place is the one task
    # that takes --collect.insert-tol (the run gives it to place's collection alone)
    return CollectConfig(task="place", episodes=1000, workers=2, image_size=64, video=1)


def _perturb() -> PerturbConfig:
    return PerturbConfig(data=Path("<run>/data"), out=Path("<run>/perturbed"), frames=32)


def _train() -> PRISMConfig:
    # the target rotation: beyond the paper (docs/prism.md); PAPER_PRISM sets "delta"
    return PRISMConfig(steps=4000, rotation_action="target", checkpoint_every=250)


def _search() -> SearchConfig:
    return SearchConfig(
        policy=Path("<run>"),
        budget=12,
        parallel=2,
        episodes=16,
        top_k=2,
        top_k_episodes=32,
        eval=EvalConfig(envs_per_worker=8),
    )


#: The held stage configs of ``RunConfig()``: what a run-owned field holds until the run sets it.
_PLACEHOLDERS: dict[str, Any] = {
    "collect": _collect(),
    "perturb": _perturb(),
    "train": _train(),
    "search": _search(),
    "report": ReportConfig(),
}


@dataclasses.dataclass(frozen=True)
class RunConfig:
    """One end-to-end run: its folder, seed and tasks, and each stage's config; the presets
    differ only in these values."""

    out: Annotated[Path, tyro.conf.arg(help="run folder")] = Path("runs/quick")
    seed: Annotated[int, tyro.conf.arg(help="seed of every stage")] = 0
    tasks: Annotated[
        tuple[str, ...], tyro.conf.arg(help=f"tasks to collect and train on, of {TASKS}")
    ] = ("reach",)
    perturb_tasks: Annotated[
        tuple[str, ...],
        tyro.conf.arg(
            help="tasks whose demonstrations get perturbed frames (of --tasks; beyond the paper, "
            "docs/collection.md); --perturb.frames 0: none, as the paper"
        ),
    ] = TASKS
    collect: CollectConfig = dataclasses.field(default_factory=_collect)
    perturb: PerturbConfig = dataclasses.field(default_factory=_perturb)
    train: PRISMConfig = dataclasses.field(default_factory=_train)
    search: SearchConfig = dataclasses.field(default_factory=_search)
    report: ReportConfig = dataclasses.field(default_factory=ReportConfig)

    def __post_init__(self) -> None:
        object.__setattr__(self, "out", Path(self.out))
        unknown = [t for t in (*self.tasks, *self.perturb_tasks) if t not in TASKS]
        if unknown or not self.tasks:
            raise RunError(
                f"tasks {list(self.tasks)} and perturb_tasks {list(self.perturb_tasks)} must be "
                f"subsets of {list(TASKS)}, tasks non-empty"
            )
        for stage, owned in RUN_OWNED.items():
            for name, by in owned.items():
                given = getattr(getattr(self, stage), name)
                if given != getattr(_PLACEHOLDERS[stage], name):
                    raise RunError(
                        f"{stage}.{name}={given!s} is the run's ({by}); set that instead"
                    )
        if self.search.eval.image_size != _PLACEHOLDERS["search"].eval.image_size:
            raise RunError("search.eval.image_size is the run's (--collect.image-size)")
        if self.search.design != "links" and not self.collect.camera_design:
            raise RunError(
                f"search.design={self.search.design} moves the camera, but the run's policy "
                "learns on today's mount alone: add --collect.camera-design, or search "
                "--search.design links"
            )

    # ------------------------------------------------------------ each stage's config, resolved
    def data_folder(self, task: str) -> Path:
        """Where the task's demonstrations go: ``<out>/data/<task>``."""
        return self.out / "data" / task

    def perturbed_folder(self, task: str) -> Path:
        """Where the task's perturbed frames go: ``<out>/data/<task>-perturbed``, with ``-next``
        for the ``next`` labels, so that runs of either labelling can share one data folder."""
        labels = self.perturb.labels
        suffix = "" if labels == "nearest" else f"-{labels}"
        return self.out / "data" / f"{task}-perturbed{suffix}"

    def perturbed_tasks(self) -> list[str]:
        """The run's tasks that get perturbed frames."""
        return [t for t in self.tasks if t in self.perturb_tasks] if self.perturb.frames else []

    def data_folders(self) -> list[Path]:
        """Every folder the policy trains on: each task's demonstrations, then the perturbed."""
        return [self.data_folder(t) for t in self.tasks] + [
            self.perturbed_folder(t) for t in self.perturbed_tasks()
        ]

    def policy_folder(self, seed: int | None = None) -> Path:
        """``<out>/policy``, or ``<out>/policy-s<seed>`` for a seed other than the run's."""
        return self.out / ("policy" if seed in (None, self.seed) else f"policy-s{seed}")

    def collect_config(self, task: str) -> CollectConfig:
        """``collect`` for ``task``; the place expert's ``insert_tol`` goes to place alone."""
        insert_tol = self.collect.insert_tol if task == "place" else None
        return dataclasses.replace(
            self.collect,
            task=task,
            out=self.data_folder(task),
            seed=self.seed,
            insert_tol=insert_tol,
        )

    def perturb_config(self, task: str) -> PerturbConfig:
        """``perturb`` for ``task``'s demonstrations, with the collection's workers."""
        return dataclasses.replace(
            self.perturb,
            data=self.data_folder(task),
            out=self.perturbed_folder(task),
            seed=self.seed,
            workers=self.collect.workers,
        )

    def train_config(self, seed: int | None = None) -> PRISMConfig:
        """``train`` into :meth:`policy_folder` (resumed where it holds a checkpoint)."""
        out = self.policy_folder(seed)
        seed = self.seed if seed is None else seed
        resume = (out / "checkpoint.pt").exists()
        return dataclasses.replace(self.train, out=out, seed=seed, resume=resume)

    def search_config(self, policy: Path, out: Path | None = None) -> SearchConfig:
        """``search`` with ``policy`` as the surrogate, into ``out`` (``<out>/search``), on the
        collection's image side."""
        evaluation = dataclasses.replace(self.search.eval, image_size=self.collect.image_size)
        return dataclasses.replace(
            self.search,
            policy=policy,
            out=self.out / "search" if out is None else out,
            seed=self.seed,
            eval=evaluation,
        )

    def report_config(self, search_dir: Path) -> ReportConfig:
        """``report`` of the search in ``search_dir``, into ``<out>/report``."""
        return dataclasses.replace(
            self.report, search_dir=search_dir, storage=self.search.storage, out=self.out / "report"
        )

    # ---------------------------------------------------------------------------- changing it
    def updated(self, **fields: Any) -> RunConfig:
        """This config with ``fields`` replaced, as a JSON config file has them: ``out``,
        ``seed``, ``tasks``, or a stage's dict, nested as the stage's config is
        (``train={"steps": 30, "model": {"image_encoder": "wide"}}``); lists become tuples.

        Raises:
            RunError: a name that is no field (``unknown fields [...]``), or a bad value.
        """
        return _replaced(self, fields, "")


def _replaced(config: Any, fields: dict[str, Any], where: str) -> Any:
    """``config`` (a dataclass) with ``fields`` replaced; a dict over a dataclass field replaces
    inside it, a list becomes a tuple, a string for a path field a ``Path``."""
    known = {f.name: f for f in dataclasses.fields(config)}
    if unknown := sorted(f"{where}{k}" for k in fields if k not in known):
        raise RunError(f"unknown fields {unknown}")
    hints = typing.get_type_hints(type(config))
    changed = {}
    for name, value in fields.items():
        current = getattr(config, name)
        if dataclasses.is_dataclass(current) and isinstance(value, dict):
            value = _replaced(current, value, f"{where}{name}.")
        elif isinstance(value, list):
            value = tuple(value)
        elif isinstance(value, str) and Path in (*typing.get_args(hints[name]), hints[name]):
            value = Path(value)
        changed[name] = value
    try:
        return dataclasses.replace(config, **changed)
    except (ValueError, TypeError) as exc:
        if isinstance(exc, RunError):
            raise
        raise RunError(f"{where or 'run'}: {exc}") from None
