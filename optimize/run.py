"""``magic run``: the whole pipeline — collection → PRISM training → morphology search → report.

``--config quick`` (the default) runs on a 2-core CPU in minutes, ``--config small`` in an estimated 40 min;
``--config paper`` is the paper's scale (for a GPU and a Ray cluster), ``paper-faithful`` the same with
the paper's PRISM (``--rotation-action delta --perturb-frames 0`` does that for any preset);
``--config FILE`` reads a JSON file of fields. Any field can be
overridden on the command line (``magic run --config quick --budget 30``). Every stage skips the work
already in the run folder and says so, so rerunning after a kill resumes.

Run folder: ``data/<task>/`` (datasets), ``policy/`` (the PRISM run), ``search/`` (the Optuna study and
``best.json``), ``report/`` and ``run.json`` (the configuration and each stage's wall time).
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from pathlib import Path
from typing import Annotated, Any, Literal

import tyro

from morphgym import TASKS, MorphgymError
from optimize.errors import OptimizeError

Stage = Literal["collect", "train", "search", "report"]


class RunError(OptimizeError):
    """A bad ``magic run`` config (preset, file or field), or a stage that could not finish."""


@dataclasses.dataclass(frozen=True)
class RunConfig:
    """One end-to-end run; the presets differ only in these numbers."""

    out: Annotated[Path, tyro.conf.arg(help="run folder")] = Path("runs/quick")
    tasks: Annotated[tuple[str, ...], tyro.conf.arg(help="tasks to collect and train on")] = (
        "reach",
    )
    episodes: Annotated[int, tyro.conf.arg(help="successful demonstrations per task")] = 1000
    morph: Annotated[str, tyro.conf.arg(help="designs of the collection: random (Alg. 1)")] = (
        "random"
    )
    perturb_frames: Annotated[
        int,
        tyro.conf.arg(
            help="expert-labelled states near each demonstration of the perturb tasks (magic "
            "perturb; beyond the paper, docs/collection.md); 0 = none, as the paper"
        ),
    ] = 32
    perturb_tasks: Annotated[
        tuple[str, ...],
        tyro.conf.arg(help="tasks whose demonstrations get perturbed frames (of --tasks)"),
    ] = ("reach",)
    image_size: Annotated[int, tyro.conf.arg(help="onboard image side [px] (paper: 150)")] = 64
    workers: Annotated[int, tyro.conf.arg(help="collection workers")] = 2
    backend: Annotated[Literal["process", "ray"], tyro.conf.arg(help="collection backend")] = (
        "process"
    )
    ray_address: Annotated[str | None, tyro.conf.arg(help="Ray cluster; default local")] = None
    train_steps: Annotated[int, tyro.conf.arg(help="PRISM optimiser steps")] = 4000
    batch_size: Annotated[int, tyro.conf.arg(help="PRISM batch size")] = 64
    image_encoder: Annotated[
        Literal["small", "wide", "keypoint"], tyro.conf.arg(help="encoder R")
    ] = "small"
    device: Annotated[str, tyro.conf.arg(help="training device: auto, cpu, cuda")] = "auto"
    rotation_action: Annotated[
        Literal["delta", "target"],
        tyro.conf.arg(
            help="what π's quaternion is: target (a world-frame orientation; beyond the paper, "
            "docs/prism.md) or delta (the paper's per-step turn)"
        ),
    ] = "target"
    search_task: Annotated[
        Literal["reach", "manipulation", "all"], tyro.conf.arg(help="tasks of the objective")
    ] = "reach"
    objective: Annotated[
        Literal["onboard", "privileged"], tyro.conf.arg(help="π_R (paper) or π_P")
    ] = "onboard"
    sampler: Annotated[Literal["tpe", "gp", "cmaes", "random"], tyro.conf.arg(help="sampler")] = (
        "tpe"
    )
    budget: Annotated[int, tyro.conf.arg(help="designs evaluated")] = 12
    parallel: Annotated[int, tyro.conf.arg(help="designs evaluated at once")] = 2
    search_episodes: Annotated[int, tyro.conf.arg(help="episodes per design and task")] = 16
    top_k: Annotated[int, tyro.conf.arg(help="best designs re-evaluated")] = 2
    top_k_episodes: Annotated[int, tyro.conf.arg(help="episodes of the re-evaluation")] = 32
    storage: Annotated[str | None, tyro.conf.arg(help="Optuna storage URL")] = None
    seed: Annotated[int, tyro.conf.arg(help="seed of every stage")] = 0

    def __post_init__(self) -> None:
        unknown = [t for t in self.tasks if t not in TASKS]
        if unknown or not self.tasks:
            raise RunError(f"tasks {list(self.tasks)} must be a non-empty subset of {list(TASKS)}")
        if self.perturb_frames < 0:
            raise RunError(f"perturb_frames must be >= 0, got {self.perturb_frames}")
        if any(t not in TASKS for t in self.perturb_tasks):
            raise RunError(f"perturb_tasks {list(self.perturb_tasks)} must be a subset of {TASKS}")


#: The paper's scale: 500k trajectories over the four sub-tasks, 150² images, 1000 designs, 50 at
#: once, 500 reach / 200 manipulation episodes per design (here one number per design and task).
_PAPER_SCALE = RunConfig(
    out=Path("runs/paper"),
    tasks=TASKS,
    episodes=125_000,
    image_size=150,
    workers=50,
    backend="ray",
    train_steps=500_000,
    batch_size=256,
    image_encoder="wide",
    search_task="all",
    budget=1000,
    parallel=50,
    search_episodes=200,
    top_k=10,
    top_k_episodes=500,
)

#: quick (the default), small and paper train PRISM as this project does (the target rotation and
#: the perturbed reach frames, beyond the paper: docs/results.md); paper-faithful is the paper's
#: scale with the paper's PRISM (row 0 of the results' tables).
PRESETS: dict[str, RunConfig] = {
    "quick": RunConfig(),
    # the scale at which π_R met its reach targets (docs/results.md); not yet run end to end here:
    # ~40 min estimated from its stages at that scale (collect 6, perturb 3, train 17, search ~10)
    "small": RunConfig(
        out=Path("runs/small"),
        episodes=5000,
        train_steps=30_000,
        budget=20,
        search_episodes=24,
        top_k=3,
        top_k_episodes=64,
    ),
    "paper": _PAPER_SCALE,
    "paper-faithful": dataclasses.replace(
        _PAPER_SCALE, out=Path("runs/paper-faithful"), perturb_frames=0, rotation_action="delta"
    ),
}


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
    fields = json.loads(path.read_text())
    known = {f.name for f in dataclasses.fields(RunConfig)}
    if set(fields) - known:
        raise RunError(f"unknown fields {sorted(set(fields) - known)} in {path}")
    for key in ("out",):
        if key in fields:
            fields[key] = Path(fields[key])
    if "tasks" in fields:
        fields["tasks"] = tuple(fields["tasks"])
    return dataclasses.replace(PRESETS["quick"], **fields), rest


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
    from morphgym.collect import CollectConfig, collect

    folders = []
    for task in cfg.tasks:
        folder = cfg.out / "data" / task
        folders.append(folder)
        summary_path = folder / "summary.json"
        if (
            summary_path.exists()
            and json.loads(summary_path.read_text())["episodes"] >= cfg.episodes
        ):
            print(f"run: collect {task}: {cfg.episodes} episodes already in {folder}, skipping")
            continue
        t0 = time.perf_counter()
        summary = collect(
            CollectConfig(
                task=task,
                episodes=cfg.episodes,
                morph=cfg.morph,
                workers=cfg.workers,
                backend=cfg.backend,
                ray_address=cfg.ray_address,
                out=folder,
                seed=cfg.seed,
                image_size=cfg.image_size,
                video=1,
            )
        )
        if summary["episodes"] < cfg.episodes:
            raise RunError(f"collect {task} ended with {summary['episodes']} episodes")
        timer(
            f"collect/{task}",
            time.perf_counter() - t0,
            episodes=summary["episodes"],
            steps_per_s=round(summary["steps_per_s"]),
        )
    for task in perturbed_tasks(cfg):
        folders.append(perturb_stage(cfg, task, timer))
    return folders


def perturbed_tasks(cfg: RunConfig) -> list[str]:
    """The tasks of the run that get perturbed frames (in ``data/<task>-perturbed``)."""
    return [t for t in cfg.tasks if t in cfg.perturb_tasks] if cfg.perturb_frames else []


def perturb_stage(cfg: RunConfig, task: str, timer: StageTimer) -> Path:
    """Expert-labelled states near the task's demonstrations (``magic perturb``); resumes."""
    from morphgym.dataset import shard_paths
    from morphgym.perturb import PerturbConfig, perturb

    data, out = cfg.out / "data" / task, cfg.out / "data" / f"{task}-perturbed"
    pcfg = PerturbConfig(
        data=data, out=out, frames=cfg.perturb_frames, seed=cfg.seed, workers=cfg.workers
    )
    meta = out / "perturb.json"
    if meta.exists():
        done = json.loads(meta.read_text())
        if done["config"] == pcfg.key() and done["shards"] == len(shard_paths(data)):
            print(f"run: perturb {task}: {done['frames']} frames already in {out}, skipping")
            return out
    t0 = time.perf_counter()
    summary = perturb(pcfg)
    timer(f"perturb/{task}", time.perf_counter() - t0, frames=summary.get("frames"))
    return out


def train_stage(cfg: RunConfig, folders: list[Path], timer: StageTimer) -> Path:
    from prism import ConfigError, ModelConfig, PRISMConfig, Trainer, load_policy
    from prism.trainer import resumed_config

    run = cfg.out / "policy"
    prism_cfg = PRISMConfig(
        out=run,
        steps=cfg.train_steps,
        batch_size=cfg.batch_size,
        seed=cfg.seed,
        device=cfg.device,
        model=ModelConfig(image_encoder=cfg.image_encoder),
        rotation_action=cfg.rotation_action,
        resume=(run / "checkpoint.pt").exists(),
        checkpoint_every=250,
    )
    if (run / "checkpoint.pt").exists():
        saved = load_policy(run)
        try:  # a policy of another configuration is an error, never silently reused
            resumed_config(saved.config, prism_cfg)
        except ConfigError as e:
            raise RunError(f"{e}; delete {str(run)!r} or give another --out") from None
        if saved.step >= cfg.train_steps:
            print(f"run: train: {run} already trained {cfg.train_steps} steps, skipping")
            return run
    t0 = time.perf_counter()
    Trainer(prism_cfg).fit([str(f) for f in folders])  # type: ignore[arg-type]
    wall = time.perf_counter() - t0
    timer("train", wall, samples_per_s=round(cfg.train_steps * cfg.batch_size / wall))
    return run


def search_stage(cfg: RunConfig, policy: Path, timer: StageTimer) -> Path:
    from optimize.search import SearchConfig, search

    out = cfg.out / "search"
    best = out / "best.json"
    if best.exists() and json.loads(best.read_text())["complete"] >= cfg.budget:
        print(f"run: search: {cfg.budget} designs already evaluated in {out}, skipping")
        return out
    t0 = time.perf_counter()
    summary = search(
        SearchConfig(
            policy=policy,
            task=cfg.search_task,
            objective=cfg.objective,
            budget=cfg.budget,
            parallel=cfg.parallel,
            sampler=cfg.sampler,
            episodes=cfg.search_episodes,
            top_k=cfg.top_k,
            top_k_episodes=cfg.top_k_episodes,
            storage=cfg.storage,
            out=out,
            seed=cfg.seed,
            image_size=cfg.image_size,
        )
    )
    wall = time.perf_counter() - t0
    timer("search", wall, designs_per_min=round(summary["complete"] / (wall / 60), 1))
    return out


def run(
    cfg: RunConfig, stages: tuple[Stage, ...] = ("collect", "train", "search", "report")
) -> dict:
    """Runs the pipeline; returns the per-stage log also written to ``run.json``."""
    cfg.out.mkdir(parents=True, exist_ok=True)
    # A rerun keeps the wall times of the stages it skips (they were measured by the earlier run).
    log_path = cfg.out / "run.json"
    log: dict[str, Any] = json.loads(log_path.read_text()) if log_path.exists() else {}
    log["config"] = json.loads(json.dumps(dataclasses.asdict(cfg), default=str))
    timer = StageTimer(log)
    t0 = time.perf_counter()
    folders = (
        collect_stage(cfg, timer)
        if "collect" in stages
        else [cfg.out / "data" / t for t in cfg.tasks]
        + [cfg.out / "data" / f"{t}-perturbed" for t in perturbed_tasks(cfg)]
    )
    policy = train_stage(cfg, folders, timer) if "train" in stages else cfg.out / "policy"
    search_dir = search_stage(cfg, policy, timer) if "search" in stages else cfg.out / "search"
    if "report" in stages:
        report_stage(cfg, search_dir, timer)
    log["last_run_wall_s"] = round(time.perf_counter() - t0, 1)
    log["total_wall_s"] = round(
        sum(v["wall_s"] for v in log.values() if isinstance(v, dict) and "wall_s" in v), 1
    )
    log_path.write_text(json.dumps(log, indent=2))
    print(f"run: done in {log['last_run_wall_s']:.0f} s; results in {cfg.out.resolve()}")
    return log


def report_stage(cfg: RunConfig, search_dir: Path, timer: StageTimer) -> None:
    try:
        from optimize.report import ReportConfig, write_report
    except ImportError:
        print("run: report: not available in this version; see search/best.json")
        return
    t0 = time.perf_counter()
    write_report(ReportConfig(search_dir=search_dir, out=cfg.out / "report"))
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
