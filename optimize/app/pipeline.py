"""``magic run``: the whole pipeline — collection → PRISM training → morphology search → report.

``--config quick`` (the default) runs on a 2-core CPU in minutes, ``--config small`` in an estimated 40 min;
``--config paper`` is the paper's scale (for a GPU and a Ray cluster), ``paper-faithful`` the same with
the paper's PRISM (``--train.rotation-action delta --collect.perturb-frames 0`` does that for any
preset); ``--config tiny`` takes seconds. ``--config FILE`` reads a JSON file of fields, nested as
:class:`RunConfig` (``{"search": {"budget": 30}}``) or by their flat names (``{"budget": 30}``).
Any field can be overridden on the command line (``magic run --config quick --search.budget 30``,
or ``--budget 30``: the flat names are aliases). Every stage skips the work already in the run
folder and says so, so rerunning after a kill resumes.

Run folder: ``data/<task>/`` (datasets), ``policy/`` (the PRISM run), ``search/`` (the Optuna study and
``best.json``), ``report/`` and ``run.json`` (the configuration and each stage's wall time).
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
    from morphgym.collect import CollectConfig, collect

    settings, folders = cfg.collect, []
    for task in settings.tasks:
        folder = cfg.out / "data" / task
        folders.append(folder)
        summary_path = folder / "summary.json"
        if (
            summary_path.exists()
            and json.loads(summary_path.read_text())["episodes"] >= settings.episodes
        ):
            print(
                f"run: collect {task}: {settings.episodes} episodes already in {folder}, skipping"
            )
            continue
        t0 = time.perf_counter()
        summary = collect(
            CollectConfig(
                task=task,
                episodes=settings.episodes,
                morph=settings.morph,
                workers=settings.workers,
                backend=settings.backend,
                ray_address=settings.ray_address,
                out=folder,
                seed=cfg.seed,
                image_size=settings.image_size,
                insert_tol=settings.insert_tol if task == "place" else None,
                video=1,
            )
        )
        if summary["episodes"] < settings.episodes:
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
    settings = cfg.collect
    if not settings.perturb_frames:
        return []
    return [t for t in settings.tasks if t in settings.perturb_tasks]


def perturbed_folder(cfg: RunConfig, task: str) -> Path:
    """Where the task's perturbed frames go: ``data/<task>-perturbed``, with ``-next`` for the
    ``next`` labels, so that runs of either labelling can share one data folder."""
    labels = cfg.collect.perturb_labels
    return cfg.out / "data" / (f"{task}-perturbed" + ("" if labels == "nearest" else f"-{labels}"))


def perturb_stage_name(cfg: RunConfig, task: str) -> str:
    """The stage's name in ``run.json``: ``perturb/<task>`` (``perturb/<task>-next``)."""
    return "perturb/" + perturbed_folder(cfg, task).name.replace("-perturbed", "")


def perturb_stage(cfg: RunConfig, task: str, timer: StageTimer) -> Path:
    """Expert-labelled states near the task's demonstrations (``magic perturb``); resumes."""
    from morphgym.dataset import shard_paths
    from morphgym.perturb import PerturbConfig, perturb

    data, out = cfg.out / "data" / task, perturbed_folder(cfg, task)
    pcfg = PerturbConfig(
        data=data,
        out=out,
        frames=cfg.collect.perturb_frames,
        seed=cfg.seed,
        workers=cfg.collect.workers,
        labels=cfg.collect.perturb_labels,
    )
    meta = out / "perturb.json"
    if meta.exists():
        done = json.loads(meta.read_text())
        if pcfg.matches(done["config"]) and done.get("shards") == len(shard_paths(data)):
            print(f"run: perturb {task}: {done['frames']} frames already in {out}, skipping")
            return out
    t0 = time.perf_counter()
    summary = perturb(pcfg)
    timer(perturb_stage_name(cfg, task), time.perf_counter() - t0, frames=summary.get("frames"))
    return out


def train_stage(
    cfg: RunConfig, folders: list[Path], timer: StageTimer, seed: int | None = None
) -> Path:
    """PRISM on ``folders`` into ``<out>/policy`` (resumed, or skipped when trained). ``seed``,
    where it is not the run's ``seed``, trains another policy on the same data into
    ``<out>/policy-s<seed>``: only the network's initialisation and its batches differ."""
    from prism import ConfigError, ModelConfig, PRISMConfig, Trainer, load_policy
    from prism.trainer import resumed_config

    seed = cfg.seed if seed is None else seed
    run, settings = cfg.out / ("policy" if seed == cfg.seed else f"policy-s{seed}"), cfg.train
    prism_cfg = PRISMConfig(
        out=run,
        steps=settings.steps,
        batch_size=settings.batch_size,
        seed=seed,
        device=settings.device,
        model=ModelConfig(image_encoder=settings.image_encoder),
        rotation_action=settings.rotation_action,
        resume=(run / "checkpoint.pt").exists(),
        checkpoint_every=250,
    )
    if (run / "checkpoint.pt").exists():
        saved = load_policy(run)
        try:  # a policy of another configuration is an error, never silently reused
            resumed_config(saved.config, prism_cfg)
        except ConfigError as e:
            raise RunError(f"{e}; delete {str(run)!r} or give another --out") from None
        if saved.step >= settings.steps:
            print(f"run: train: {run} already trained {settings.steps} steps, skipping")
            return run
    t0 = time.perf_counter()
    Trainer(prism_cfg).fit([str(f) for f in folders])  # type: ignore[arg-type]
    wall = time.perf_counter() - t0
    timer(
        run.name.replace("policy", "train"),
        wall,
        samples_per_s=round(settings.steps * settings.batch_size / wall),
    )
    return run


def search_config(cfg: RunConfig, policy: Path, out: Path) -> SearchConfig:
    """The search of ``cfg`` (its search settings and seed, the collection's image size) with
    ``policy`` as the surrogate, into ``out``."""
    from optimize.evaluate import EvalConfig
    from optimize.search import SearchConfig

    fields = {f.name: getattr(cfg.search, f.name) for f in dataclasses.fields(cfg.search)}
    evaluation = dataclasses.asdict(fields.pop("eval"))
    return SearchConfig(
        **fields,
        policy=policy,
        out=out,
        seed=cfg.seed,
        eval=EvalConfig(image_size=cfg.collect.image_size, **evaluation),
    )


def search_stage(cfg: RunConfig, policy: Path, timer: StageTimer) -> Path:
    from optimize.search import search

    out, settings = cfg.out / "search", cfg.search
    best = out / "best.json"
    done = json.loads(best.read_text()) if best.exists() else {}
    if done.get("complete", 0) + (done.get("pruned") or 0) >= settings.budget:  # pruned: finished
        print(f"run: search: {settings.budget} designs already evaluated in {out}, skipping")
        return out
    t0 = time.perf_counter()
    summary = search(search_config(cfg, policy, out))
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
        else [cfg.out / "data" / t for t in cfg.collect.tasks]
        + [perturbed_folder(cfg, t) for t in perturbed_tasks(cfg)]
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
    write_report(
        ReportConfig(
            search_dir=search_dir,
            storage=cfg.search.storage,
            out=cfg.out / "report",
            top_k=cfg.report.top_k,
            videos=cfg.report.videos,
            video_steps=cfg.report.video_steps,
        )
    )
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
