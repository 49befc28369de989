"""``magic run``: the whole pipeline — collection → PRISM training → morphology search → report.

``--config quick`` (the default) runs on a 2-core CPU in minutes, ``--config small`` in an estimated 40 min;
``--config paper`` is the paper's scale (for a GPU and a Ray cluster), ``paper-faithful`` the same with
the paper's PRISM (``--train.rotation-action delta --perturb.frames 0`` does that for any
preset); ``--config tiny`` takes seconds. ``--config FILE`` reads a JSON file of fields, nested as
:class:`RunConfig` is (``{"search": {"budget": 30}, "train": {"model": {"image_encoder": "wide"}}}``)
over the quick preset. Any field of a stage's config can be overridden on the command line
(``magic run --config quick --search.budget 30``). Every stage skips the work already in the run
folder and says so, so rerunning after a kill resumes.

Run folder: ``data/<task>/`` (datasets), ``policy/`` (the PRISM run), ``search/`` (the Optuna study and
``best.json``), ``report/`` and ``run.json`` (the configuration, each stage's as it ran, and each
stage's wall time).
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import tyro

from morphgym import MorphgymError
from optimize.app.config import RunConfig, RunError
from optimize.app.presets import PRESETS
from optimize.errors import OptimizeError

if TYPE_CHECKING:  # the stages import it when they run: --help stays fast
    from optimize.search import SearchConfig

Stage = Literal["collect", "train", "search", "report"]


def _split_config(argv: list[str]) -> tuple[RunConfig, list[str]]:
    """Takes ``--config NAME|FILE`` out of argv and returns the base config and the rest."""
    rest, name = [], "quick"
    it = iter(argv)
    for arg in it:
        if arg == "--config":
            name = next(it, "")
        elif arg.startswith("--config="):
            name = arg.split("=", 1)[1]
        else:
            rest.append(arg)
    if name in PRESETS:
        return PRESETS[name], rest
    path = Path(name)
    if not path.is_file():
        raise RunError(f"--config {name!r} is not one of {sorted(PRESETS)} nor a file")
    try:
        return PRESETS["quick"].updated(**json.loads(path.read_text())), rest
    except RunError as exc:
        raise RunError(f"{exc} in {path}") from None


class StageTimer:
    """Prints and records the wall time of each stage (in the ``log`` that becomes ``run.json``);
    the experiment scripts time their stages with it too."""

    def __init__(self, log: dict[str, Any]) -> None:
        self.log = log

    def __call__(self, stage: str, seconds: float, **figures: Any) -> None:
        self.log[stage] = {"wall_s": round(seconds, 1), **figures}
        extra = ", ".join(f"{k} {v}" for k, v in figures.items())
        print(f"run: stage {stage} took {seconds:.0f} s" + (f" ({extra})" if extra else ""))


def collect_stage(cfg: RunConfig, timer: StageTimer) -> list[Path]:
    """Each task's demonstrations (``magic collect``) and perturbed frames (``magic perturb``);
    skips what the run folder holds. Returns every folder the policy trains on."""
    from morphgym.collect import collect

    for task in cfg.tasks:
        ccfg = cfg.collect_config(task)
        summary_path = ccfg.out / "summary.json"
        if (
            summary_path.exists()
            and json.loads(summary_path.read_text())["episodes"] >= ccfg.episodes
        ):
            print(f"run: collect {task}: {ccfg.episodes} episodes already in {ccfg.out}, skipping")
            continue
        t0 = time.perf_counter()
        summary = collect(ccfg)
        if summary["episodes"] < ccfg.episodes:
            raise RunError(f"collect {task} ended with {summary['episodes']} episodes")
        timer(
            f"collect/{task}",
            time.perf_counter() - t0,
            episodes=summary["episodes"],
            steps_per_s=round(summary["steps_per_s"]),
        )
    for task in cfg.perturbed_tasks():
        perturb_stage(cfg, task, timer)
    return cfg.data_folders()


def perturb_stage_name(cfg: RunConfig, task: str) -> str:
    """The stage's name in ``run.json``: ``perturb/<task>`` (``perturb/<task>-next``)."""
    return "perturb/" + cfg.perturbed_folder(task).name.replace("-perturbed", "")


def perturb_stage(cfg: RunConfig, task: str, timer: StageTimer) -> Path:
    """Expert-labelled states near the task's demonstrations (``magic perturb``); resumes."""
    from morphgym.dataset import shard_paths
    from morphgym.perturb import perturb

    pcfg = cfg.perturb_config(task)
    meta = pcfg.out / "perturb.json"
    if meta.exists():
        done = json.loads(meta.read_text())
        if pcfg.matches(done["config"]) and done.get("shards") == len(shard_paths(pcfg.data)):
            print(f"run: perturb {task}: {done['frames']} frames already in {pcfg.out}, skipping")
            return pcfg.out
    t0 = time.perf_counter()
    summary = perturb(pcfg)
    timer(perturb_stage_name(cfg, task), time.perf_counter() - t0, frames=summary.get("frames"))
    return pcfg.out


def train_stage(
    cfg: RunConfig, folders: list[Path], timer: StageTimer, seed: int | None = None
) -> Path:
    """PRISM on ``folders`` into ``<out>/policy`` (resumed, or skipped when trained). ``seed``,
    where it is not the run's ``seed``, trains another policy on the same data into
    ``<out>/policy-s<seed>``: only the network's initialisation and its batches differ."""
    from prism import ConfigError, Trainer, load_policy
    from prism.trainer import resumed_config

    prism_cfg = cfg.train_config(seed)
    run = prism_cfg.out
    if prism_cfg.resume:
        saved = load_policy(run)
        try:  # a policy of another configuration is an error, never silently reused
            resumed_config(saved.config, prism_cfg)
        except ConfigError as e:
            raise RunError(f"{e}; delete {str(run)!r} or give another --out") from None
        if saved.step >= prism_cfg.steps:
            print(f"run: train: {run} already trained {prism_cfg.steps} steps, skipping")
            return run
    t0 = time.perf_counter()
    Trainer(prism_cfg).fit([str(f) for f in folders])  # type: ignore[arg-type]
    wall = time.perf_counter() - t0
    timer(
        run.name.replace("policy", "train"),
        wall,
        samples_per_s=round(prism_cfg.steps * prism_cfg.batch_size / wall),
    )
    return run


def search_stage(cfg: RunConfig, policy: Path, timer: StageTimer) -> SearchConfig:
    """The search with ``policy`` as the surrogate (``magic optimize``), skipped when finished;
    returns its config, which the report goes on from."""
    from optimize.search import search

    scfg = cfg.search_config(policy)
    best = scfg.out / "best.json"
    done = json.loads(best.read_text()) if best.exists() else {}
    if done.get("complete", 0) + (done.get("pruned") or 0) >= scfg.budget:  # pruned: finished
        print(f"run: search: {scfg.budget} designs already evaluated in {scfg.out}, skipping")
        return scfg
    t0 = time.perf_counter()
    summary = search(scfg)
    wall = time.perf_counter() - t0
    timer("search", wall, designs_per_min=round(summary["complete"] / (wall / 60), 1))
    return scfg


def run(
    cfg: RunConfig, stages: tuple[Stage, ...] = ("collect", "train", "search", "report")
) -> dict:
    """Runs the pipeline; returns the per-stage log also written to ``run.json``."""
    cfg.out.mkdir(parents=True, exist_ok=True)
    # A rerun keeps the wall times of the stages it skips (they were measured by the earlier run).
    log_path = cfg.out / "run.json"
    log: dict[str, Any] = json.loads(log_path.read_text()) if log_path.exists() else {}
    log["config"] = _jsonable(dataclasses.asdict(cfg))
    log["stages"] = _jsonable(
        {
            "collect": {t: dataclasses.asdict(cfg.collect_config(t)) for t in cfg.tasks},
            "perturb": {
                t: dataclasses.asdict(cfg.perturb_config(t)) for t in cfg.perturbed_tasks()
            },
            "train": dataclasses.asdict(cfg.train_config()),
            "search": dataclasses.asdict(cfg.search_config(cfg.policy_folder())),
            "report": dataclasses.asdict(cfg.report_config(cfg.out / "search")),
        }
    )
    timer = StageTimer(log)
    t0 = time.perf_counter()
    folders = collect_stage(cfg, timer) if "collect" in stages else cfg.data_folders()
    policy = train_stage(cfg, folders, timer) if "train" in stages else cfg.policy_folder()
    search = search_stage(cfg, policy, timer) if "search" in stages else cfg.search_config(policy)
    if "report" in stages:
        report_stage(cfg, search, timer)
    log["last_run_wall_s"] = round(time.perf_counter() - t0, 1)
    log["total_wall_s"] = round(
        sum(v["wall_s"] for v in log.values() if isinstance(v, dict) and "wall_s" in v), 1
    )
    log_path.write_text(json.dumps(log, indent=2))
    print(f"run: done in {log['last_run_wall_s']:.0f} s; results in {cfg.out.resolve()}")
    return log


def _jsonable(value: Any) -> Any:
    return json.loads(json.dumps(value, default=str))


def report_stage(cfg: RunConfig, search: SearchConfig, timer: StageTimer) -> None:
    """The report of the search ``search`` ran (``magic report``), into ``<out>/report``."""
    from optimize.report import write_report

    t0 = time.perf_counter()
    write_report(cfg.report_config(search.out), search)
    timer("report", time.perf_counter() - t0)


def main(argv: list[str] | None = None) -> int:
    try:
        base, rest = _split_config(list(sys.argv[1:] if argv is None else argv))
        cfg = tyro.cli(RunConfig, args=rest, default=base, prog="magic run")
    except RunError as exc:
        print(f"magic run: error: {exc}", file=sys.stderr)
        return 2
    # After parsing, so that --help stays fast; every run imports it in its stages anyway.
    from prism import PrismError

    try:
        run(cfg)
    except (MorphgymError, PrismError, OptimizeError) as exc:
        # One line and status 2, as magic train and magic optimize print their errors.
        print(f"magic run: error: {exc}", file=sys.stderr)
        return 2
    return 0
