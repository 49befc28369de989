"""``magic report``: the best designs of a search against the human-expert design, as a folder.

Writes under ``--out``: ``report.md`` (the page; with the camera mount's table where it varied),
``report.json`` (its numbers), ``history.png`` (value per trial, running best, human baseline),
``importances.png`` (Optuna's, when the study is large enough), ``lengths.png`` (link lengths of the
best and the human design), ``designs.png`` (overview and onboard view of both at each task's reset)
and ``human.mp4`` / ``best.mp4`` (a rollout of each: overview | onboard, one episode per task).
Success rates come from ``best.json`` and the trials' own records where they hold the asked number of
episodes, else from :func:`optimize.search.surrogate_results`, on the same seeds for every design.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import shutil
import sys
import time
import warnings
from pathlib import Path
from typing import Annotated, Any, Literal

import gymnasium as gym
import imageio.v2 as imageio
import numpy as np
import optuna
import tyro
from matplotlib.figure import Figure

import morphgym
from morphgym import BASE_LENGTHS, DELTA_RANGES, LINKS, Morphology, side_by_side
from morphgym.constants import CONTROL_HZ, OVERVIEW_SIZE
from morphgym.episode import Act, EpisodeResult, rollout
from optimize.design_space import camera_table, needs_camera
from optimize.errors import OptimizeError
from optimize.evaluate import HELD_OUT_SEED, image_size_for, wilson_interval
from optimize.pruning import cost_lines, total_env_steps, trial_costs
from optimize.search import (
    TASK_GROUPS,
    SearchConfig,
    SearchError,
    study_storage,
    surrogate_results,
)


class ReportError(OptimizeError):
    """A study or an option the report cannot work from."""


@dataclasses.dataclass(frozen=True)
class ReportConfig:
    """Write the report of a morphology search."""

    study: Annotated[str, tyro.conf.arg(help="study name")] = "magic"
    search_dir: Annotated[
        Path, tyro.conf.arg(help="the search's --out: holds best.json and the default journal")
    ] = Path("runs/search")
    storage: Annotated[
        str | None, tyro.conf.arg(help="Optuna storage URL; default: study.journal in --search-dir")
    ] = None
    out: Annotated[Path, tyro.conf.arg(help="report folder")] = Path("runs/report")
    top_k: Annotated[int, tyro.conf.arg(help="best designs in the table")] = 3
    objective: Annotated[
        Literal["onboard", "privileged", "expert"] | None,
        tyro.conf.arg(help="mode of re-evaluations and videos; default: the search's"),
    ] = None
    policy: Annotated[
        Path | None, tyro.conf.arg(help="PRISM run or checkpoint; default: the search's")
    ] = None
    episodes: Annotated[
        int | None,
        tyro.conf.arg(help="paired episodes per design and task; default: the search's top-k"),
    ] = None
    videos: Annotated[bool, tyro.conf.arg(help="write a rollout video of each design")] = True
    video_steps: Annotated[int, tyro.conf.arg(help="most env steps per task in a video")] = 200

    def __post_init__(self) -> None:
        for name in ("top_k", "video_steps"):
            if getattr(self, name) < 1:
                raise ReportError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.episodes is not None and self.episodes < 1:
            raise ReportError(f"episodes must be >= 1, got {self.episodes}")


@dataclasses.dataclass(frozen=True)
class Design:
    """One row of the report: a design and its success per task, ``(successes, episodes)``."""

    name: str
    trial: int | None
    morph: Morphology
    search_value: float | None
    per_task: dict[str, tuple[int, int]]
    diagnostics: dict[str, dict[str, dict[str, float]]] = dataclasses.field(default_factory=dict)
    """Per task, ``EvalResult.diagnostics()``: median final and smallest task terms."""

    @property
    def mean(self) -> float:
        return float(np.mean([k / n for k, n in self.per_task.values()]))

    def cell(self, task: str) -> str:
        k, n = self.per_task[task]
        lo, hi = wilson_interval(k, n)
        return f"{k / n:.2f} [{lo:.2f}, {hi:.2f}]"


def load_study(cfg: ReportConfig) -> optuna.Study:
    """The finished search's study; a missing journal or study name is a :class:`ReportError`."""
    where = cfg.storage or cfg.search_dir / "study.journal"
    if cfg.storage is None and not Path(where).is_file():
        raise ReportError(f"no study journal {where}; pass the search's --out as --search-dir")
    storage = study_storage(cfg.search_dir, cfg.storage)
    try:
        return optuna.load_study(study_name=cfg.study, storage=storage)
    except KeyError:
        names = optuna.get_all_study_names(storage)
        raise ReportError(f"no study {cfg.study!r} in {where}; studies there: {names}") from None


def search_config(cfg: ReportConfig, study: optuna.Study) -> SearchConfig:
    """The search's config as the study keeps it (either form, :meth:`SearchConfig.from_stored`),
    with the report's overrides."""
    stored = study.user_attrs.get("config", {})
    objective = cfg.objective or stored.get("objective")
    if objective is None:
        raise ReportError(
            f"study {cfg.study!r} stores no search config; pass --objective (and --policy)"
        )
    policy = None if objective == "expert" else cfg.policy or stored.get("policy")
    overrides = {"study": cfg.study, "storage": cfg.storage, "out": cfg.search_dir}
    try:
        return SearchConfig.from_stored(stored, objective=objective, policy=policy, **overrides)
    except OptimizeError as exc:
        raise ReportError(f"objective {objective!r}: {exc}") from None


def collect_designs(
    cfg: ReportConfig, scfg: SearchConfig, study: optuna.Study
) -> tuple[Design, list[Design]]:
    """The human design and the ``top_k`` best, ranked by the paired success rate."""
    complete = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    if not complete:
        raise ReportError(f"study {cfg.study!r} has no complete trial yet")
    complete.sort(key=lambda t: -math.inf if t.value is None else t.value, reverse=True)
    episodes = cfg.episodes or scfg.top_k_episodes
    known = _known_rates(scfg, study.user_attrs.get("config", {}), complete)

    def design(name: str, trial: optuna.trial.FrozenTrial | None) -> Design:
        morph = Morphology.human() if trial is None else Morphology.from_any(trial.params)
        rates, why = (
            (None, {}) if trial is None else known.get((trial.number, episodes), (None, {}))
        )
        if rates is None:
            print(f"report: evaluating {name} design on {episodes} episodes per task")
            results = surrogate_results(scfg, morph, episodes)
            rates = {task: r.success_rate for task, r in results.items()}
            why = {task: r.diagnostics() for task, r in results.items()}
        per_task = {task: (round(rate * episodes), episodes) for task, rate in rates.items()}
        value = None if trial is None else trial.value
        number = None if trial is None else trial.number
        return Design(name, number, morph, value, per_task, why)

    baseline = next((t for t in complete if t.user_attrs.get("baseline") == "human"), None)
    human = design("human", baseline)
    top = [
        human if t is baseline else design(f"trial {t.number}", t) for t in complete[: cfg.top_k]
    ]
    top.sort(key=lambda d: (-d.mean, -(d.search_value or 0.0)))
    top = [
        dataclasses.replace(d, name="best" if i == 0 else f"top {i + 1}") for i, d in enumerate(top)
    ]
    return human, top


def _known_rates(
    scfg: SearchConfig, stored: dict[str, Any], trials: list[optuna.trial.FrozenTrial]
) -> dict[tuple[int, int], tuple[dict[str, float], dict[str, Any]]]:
    """Per-task success rates and diagnostics the search measured, by (trial number, episodes).

    None when the report measures differently from the search (another objective or policy) or
    the study does not say how the search measured (no stored config).
    """
    policy = None if scfg.policy is None else str(scfg.policy.resolve())
    if stored.get("objective") != scfg.objective or stored.get("policy") != policy:
        return {}
    tasks = set(TASK_GROUPS[scfg.task])
    known = {
        (t.number, t.user_attrs.get("episodes", scfg.episodes)): (
            t.user_attrs["per_task"],
            t.user_attrs.get("diagnostics", {}),
        )
        for t in trials
        if set(t.user_attrs.get("per_task", {})) == tasks
    }
    best = scfg.out / "best.json"
    summary = json.loads(best.read_text()) if best.is_file() else {}
    if summary.get("study") == scfg.study:
        for row in summary.get("top_k", []):
            if set(row["per_task"]) == tasks:
                known[(row["trial"], scfg.top_k_episodes)] = (
                    row["per_task"],
                    row.get("diagnostics", {}),
                )
    return known


# ---------------------------------------------------------------------------- plots
def plot_history(study: optuna.Study, human: Design, path: Path) -> None:
    """Value of each complete trial, the running best and the human baseline."""
    trials = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    x = np.array([t.number for t in trials])
    y = np.array([t.value for t in trials])
    fig = Figure(figsize=(7, 4), layout="constrained")
    ax = fig.add_subplot()
    ax.scatter(x, y, s=18, label="trial")
    ax.step(x, np.maximum.accumulate(y), where="post", color="C1", label="running best")
    pruned = [
        (t.number, t.value)
        for t in study.trials
        if t.state == optuna.trial.TrialState.PRUNED and t.value is not None
    ]
    if pruned:
        ax.scatter(
            [n for n, _ in pruned],
            [v for _, v in pruned],
            s=18,
            marker="x",
            color="0.6",
            label="pruned (value at its last rung)",
        )
    if human.search_value is not None:
        ax.axhline(human.search_value, color="k", ls="--", lw=1, label="human design")
    failed = sum(t.state == optuna.trial.TrialState.FAIL for t in study.trials)
    title = f"optimisation history ({len(trials)} complete, {len(pruned)} pruned, {failed} failed)"
    ax.set(xlabel="trial", ylabel="surrogate (mean success rate)", title=title)
    ax.legend(loc="lower right")
    fig.savefig(path, dpi=100)


def plot_importances(study: optuna.Study, path: Path) -> dict[str, float] | str:
    """Optuna's parameter importances as a bar chart; a note instead when the study is too small."""
    complete = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    if len(complete) < 2 or len({t.value for t in complete}) < 2:
        return (
            f"not computed: {len(complete)} complete trial(s) with "
            f"{len({t.value for t in complete})} distinct value(s); importances need at least two"
        )
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            importances = optuna.importance.get_param_importances(study)
        except (RuntimeError, ValueError) as exc:
            return f"not computed: {exc}"
    notes = [str(w.message) for w in caught if "importance" in str(w.message).lower()]
    if notes:
        return f"not computed: {notes[0]}"
    fig = Figure(figsize=(6, 3.5), layout="constrained")
    ax = fig.add_subplot()
    names = list(importances)[::-1]
    ax.barh(names, [importances[n] for n in names])
    ax.set(xlabel="importance", title="parameter importances")
    fig.savefig(path, dpi=100)
    return dict(importances)


def plot_lengths(human: Design, best: Design, path: Path) -> None:
    """Absolute link lengths of the human and the best design, side by side."""
    x = np.arange(len(LINKS))
    fig = Figure(figsize=(7, 3.5), layout="constrained")
    ax = fig.add_subplot()
    for i, d in enumerate((human, best)):
        lengths = d.morph.lengths()
        ax.bar(x + (i - 0.5) * 0.4, [lengths[k] for k in LINKS], 0.4, label=d.name)
    ax.set_xticks(x, LINKS)
    ax.set(ylabel="length [m]", title="link lengths")
    ax.legend()
    fig.savefig(path, dpi=100)


# ---------------------------------------------------------------------------- renders and videos
def replay(
    scfg: SearchConfig, morph: Morphology, steps: int, video: Path | None
) -> tuple[list[np.ndarray], dict[str, dict[str, Any]]]:
    """One episode per task (seed ``scfg.seed``) with the policy, or the expert in mode ``expert``.

    Args:
        scfg: the search's config (tasks, objective, policy, image size, seed).
        morph: the design.
        steps: most env steps per task; without ``video`` only the reset is rendered.
        video: the mp4 to write (20 fps, overview (480 × 640) | onboard (480 × 480) frames, the
            tasks in turn), or ``None``.

    Returns:
        the frame at the reset of each task, and with ``video`` each task's outcome
        (success, steps).
    """
    policy = None
    if scfg.objective != "expert":
        from prism import load_acting

        policy = load_acting(scfg.policy)  # type: ignore[arg-type]  # a run or an ensemble
    firsts: list[np.ndarray] = []
    outcomes: dict[str, dict[str, Any]] = {}
    writer = (
        None
        if video is None
        else imageio.get_writer(video, fps=int(CONTROL_HZ), macro_block_size=1)
    )
    try:
        for task in TASK_GROUPS[scfg.task]:
            with gym.make(
                morphgym.ENV_IDS[task],
                morph=morph,
                image_size=image_size_for(scfg.eval.image_size, policy),
                render_mode="rgb_array",
                rotation_action="delta" if policy is None else policy.rotation_action,
                camera_design=needs_camera(morph, policy),
            ) as env:
                result = _replay_episode(env, scfg, policy, writer, steps, firsts)
            if writer is not None:
                outcomes[task] = {"success": result.success, "steps": result.steps}
    finally:
        if writer is not None:
            writer.close()
    return firsts, outcomes


def _replay_episode(
    env: gym.Env, scfg: SearchConfig, policy: Any, writer: Any, steps: int, firsts: list[np.ndarray]
) -> EpisodeResult:
    """:func:`replay`'s episode of ``env``: its reset's frame onto ``firsts`` and, with a
    ``writer`` (imageio's), that frame and one a step, at most ``steps`` (without: no step)."""
    import mujoco  # after morphgym, which chooses the GL backend (EGL) before mujoco loads

    expert = None if policy is not None else morphgym.make_expert(env)
    if expert is not None:
        act: Act = expert.act
    else:  # as the evaluator acts: a chunked head's temporal ensemble
        from prism.policy import ChunkFollower, Mode

        mode: Mode = "privileged" if scfg.objective == "privileged" else "onboard"
        act = functools.partial(ChunkFollower(policy, 1).act, slots=0, mode=mode)
    side = OVERVIEW_SIZE[0]
    with mujoco.Renderer(env.unwrapped.model, side, side) as onboard:  # type: ignore[attr-defined]

        def shot() -> np.ndarray:  # overview | onboard of the env's state: (480, 1120, 3) uint8
            onboard.update_scene(env.unwrapped.data, camera="onboard")  # type: ignore[attr-defined]
            return side_by_side(env.render(), onboard.render())

        def first(obs: dict[str, Any], info: dict[str, Any]) -> None:
            firsts.append(shot())
            if writer is not None:
                writer.append_data(firsts[-1])

        def frame(obs: dict[str, Any], action: np.ndarray, reward: float, info: dict) -> None:
            writer.append_data(shot())

        seed, most = HELD_OUT_SEED + scfg.seed, 0 if writer is None else steps
        return rollout(env, act, seed, expert=expert, on_reset=first, on_step=frame, max_steps=most)


# ---------------------------------------------------------------------------- the page
def _fmt(value: float | None) -> str:
    return "—" if value is None else f"{value:.2f}"


_UNITS = {"goal_distance": ("mm", 1000.0), "goal_angle": ("°", 180.0 / math.pi)}


def _why_lines(designs: list[Design], tasks: tuple[str, ...]) -> list[str]:
    """A table of why episodes fail: per design and task, the median final and smallest terms."""
    rows = []
    for d in designs:
        for task in tasks:
            why = d.diagnostics.get(task)
            if not why:
                continue
            cells = []
            for key in sorted(why.get("final", {})):
                unit, factor = _UNITS.get(key, ("", 1.0))
                final, smallest = why["final"][key], why.get("smallest", {}).get(key)
                low = "" if smallest is None else f" (smallest {smallest * factor:.3g})"
                cells.append(f"{key} {final * factor:.3g}{unit}{low}")
            rows.append(f"| {d.name} | {task} | {'; '.join(cells)} |")
    if not rows:
        return []
    return [
        "",
        "Why episodes fail: the median over the episodes of each task term at the last step, and "
        "of the smallest value it took (reach: distance and angle to the goal).",
        "",
        "| design | task | median final (smallest) |",
        "|---|---|---|",
        *rows,
    ]


def _markdown(
    cfg: ReportConfig,
    scfg: SearchConfig,
    study: optuna.Study,
    human: Design,
    top: list[Design],
    importances: dict[str, float] | str,
    outcomes: dict[str, dict[str, dict[str, Any]]],
) -> str:
    best, tasks = top[0], TASK_GROUPS[scfg.task]
    n = next(iter(best.per_task.values()))[1]
    states = [t.state for t in study.trials]
    complete = states.count(optuna.trial.TrialState.COMPLETE)
    failed = states.count(optuna.trial.TrialState.FAIL)
    pruned = states.count(optuna.trial.TrialState.PRUNED)
    rungs = (
        ""
        if scfg.pruner == "none"
        else f", pruner `{scfg.pruner}` in rungs of {' → '.join(map(str, scfg.rungs))}"
    )
    mode = {"onboard": "π_R (onboard camera)", "privileged": "π_P (privileged state)"}
    lines = [
        f"# Morphology search `{cfg.study}`",
        "",
        f"- objective: `{scfg.objective}` — {mode.get(scfg.objective, 'the scripted expert')}"
        + ("" if scfg.policy is None else f", policy `{scfg.policy}`"),
        f"- tasks: `{scfg.task}` ({', '.join(tasks)}); sampler `{scfg.sampler}`, seed {scfg.seed}",
        f"- trials: {len(states)} ({complete} complete, {pruned} pruned, {failed} failed), "
        f"{scfg.episodes} episodes per design and task in the search{rungs}; "
        f"{total_env_steps(study):,} env steps",
        "",
        "## Best designs against the human design",
        "",
        f"Success rate per task with its 95 % Wilson interval over {n} paired episodes (seeds "
        f"{HELD_OUT_SEED + scfg.seed}–{HELD_OUT_SEED + scfg.seed + n - 1}, the same for every "
        f"design; the first {min(n, scfg.episodes)} are the search's own, so the best designs' "
        "rates there are biased up); *search* is the trial's value during the search.",
        "",
        "| design | trial | " + " | ".join(tasks) + " | mean | search |",
        "|---|---|" + "---|" * len(tasks) + "---|---|",
    ]
    for d in [human, *top]:
        cells = " | ".join(d.cell(t) for t in tasks)
        trial = "—" if d.trial is None else str(d.trial)
        lines.append(f"| {d.name} | {trial} | {cells} | {d.mean:.2f} | {_fmt(d.search_value)} |")
    lines += _why_lines([human, *top], tasks)
    same = best.trial is not None and best.trial == human.trial
    deltas = ", ".join(f"{k} {v:+.3f}" for k, v in best.morph.design_dict().items())
    lines += [
        "",
        "The best design is the human design: no design of this study beat it."
        if same
        else f"The best design (trial {best.trial}) has deltas [m]: {deltas}; "
        f"mean success {best.mean:.2f} against {human.mean:.2f} for the human design.",
        "",
        "## Link deltas and lengths",
        "",
        "| link | range [m] | human [m] | "
        + " | ".join(f"{d.name} Δ [m] | {d.name} [m]" for d in top)
        + " |",
        "|---|---|---|" + "---|---|" * len(top),
    ]
    for k in LINKS:
        lo, hi = DELTA_RANGES[k]
        cols = " | ".join(f"{getattr(d.morph, k):+.3f} | {d.morph.lengths()[k]:.3f}" for d in top)
        lines.append(f"| {k} | {lo:+.2f} … {hi:+.2f} | {BASE_LENGTHS[k]:.3f} | {cols} |")
    lines += camera_table(top, scfg.design)
    lines += [
        "",
        "![link lengths of the human and the best design](lengths.png)",
        "",
        "## Optimisation history",
        "",
        "![value per trial, running best and human baseline](history.png)",
        "",
        "## Parameter importances",
        "",
    ]
    if isinstance(importances, str):
        lines.append(f"Parameter importances {importances}.")
    else:
        lines += ["| link | importance |", "|---|---|"]
        lines += [f"| {k} | {v:.3f} |" for k, v in importances.items()]
        lines += ["", "![parameter importances](importances.png)"]
    if cost := cost_lines(study, tasks):
        lines += ["", *cost]
    lines += [
        "",
        "## Renders",
        "",
        f"At the reset of each task (seed {scfg.seed}); one row per task ({', '.join(tasks)}); "
        "left the human design, right the best design; each as overview (480 × 640) | onboard "
        "camera (480 × 480, the view the policy sees at "
        f"{_image_size(scfg)} × {_image_size(scfg)}).",
        "",
        "![human and best design, overview and onboard](designs.png)",
    ]
    if outcomes:
        actor = "the scripted expert" if scfg.objective == "expert" else f"`{scfg.objective}`"
        lines += [
            "",
            "## Rollout videos",
            "",
            f"One episode per task (seed {scfg.seed}) driven by {actor}; overview | onboard.",
            "",
            "| design | video | " + " | ".join(tasks) + " |",
            "|---|---|" + "---|" * len(tasks),
        ]
        for name, per_task in outcomes.items():
            cells = " | ".join(
                f"{'success' if o['success'] else 'failure'} after {o['steps']} steps"
                for o in per_task.values()
            )
            lines.append(f"| {name} | [{name}.mp4]({name}.mp4) | {cells} |")
    return "\n".join(lines) + "\n"


def write_report(cfg: ReportConfig, search: SearchConfig | None = None) -> Path:
    """Writes the report folder; returns the path of ``report.md``.

    Args:
        cfg: the report's config.
        search: the config the search ran with (``magic run`` passes the one it ran); None: the
            one the study stores, with ``cfg``'s overrides (``magic report``).
    """
    t0 = time.perf_counter()
    study = load_study(cfg)
    scfg = search_config(cfg, study) if search is None else search
    human, top = collect_designs(cfg, scfg, study)
    best = top[0]
    cfg.out.mkdir(parents=True, exist_ok=True)
    plot_history(study, human, cfg.out / "history.png")
    importances = plot_importances(study, cfg.out / "importances.png")
    plot_lengths(human, best, cfg.out / "lengths.png")
    rows: list[list[np.ndarray]] = []
    outcomes: dict[str, dict[str, dict[str, Any]]] = {}
    for d in (human, best):
        video = cfg.out / f"{d.name}.mp4" if cfg.videos else None
        if d is best and best.trial is not None and best.trial == human.trial:
            firsts, outcome = rows[0], outcomes.get(human.name, {})  # the same design and episodes
            if video is not None:
                shutil.copyfile(cfg.out / f"{human.name}.mp4", video)
        else:
            firsts, outcome = replay(scfg, d.morph, cfg.video_steps, video)
        rows.append(firsts)
        if video is not None:
            outcomes[d.name] = outcome
    gap = np.full((rows[0][0].shape[0], 16, 3), 255, np.uint8)
    grid = [np.concatenate([h, gap, b], axis=1) for h, b in zip(*rows)]
    imageio.imwrite(cfg.out / "designs.png", np.concatenate(grid, axis=0))
    page = cfg.out / "report.md"
    page.write_text(_markdown(cfg, scfg, study, human, top, importances, outcomes))
    numbers = {
        "study": cfg.study,
        "config": json.loads(json.dumps(dataclasses.asdict(cfg), default=str)),
        "search_config": scfg.to_stored(),  # as resolved with the overrides: what was evaluated
        "objective": scfg.objective,
        "designs": [
            {
                "name": d.name,
                "trial": d.trial,
                "morph": d.morph.design_dict(),
                "lengths": d.morph.lengths(),
                "search_value": d.search_value,
                "per_task": {
                    t: {"successes": k, "episodes": n, "interval": wilson_interval(k, n)}
                    for t, (k, n) in d.per_task.items()
                },
            }
            for d in [human, *top]
        ],
        "importances": importances,
        "videos": outcomes,
        "env_steps": total_env_steps(study),
        "trials": trial_costs(study),
    }
    (cfg.out / "report.json").write_text(json.dumps(numbers, indent=2))
    print(f"report: wrote {page} in {time.perf_counter() - t0:.1f} s")
    return page


def main(argv: list[str] | None = None) -> int:
    cfg = tyro.cli(ReportConfig, args=argv, prog="magic report")
    from prism import PrismError  # here: the report's other paths need no torch

    try:
        write_report(cfg)
    except (ReportError, SearchError, PrismError) as exc:  # a bad study, storage or policy
        print(f"magic report: {exc}", file=sys.stderr)
        return 2
    return 0


def _image_size(scfg: SearchConfig) -> int:
    """The onboard image side the search scored designs at (the policy's when it named none)."""
    from prism import load_acting

    size = scfg.eval.image_size
    named = size is not None or scfg.policy is None
    return image_size_for(size, None if named else load_acting(scfg.policy))  # type: ignore[arg-type]
