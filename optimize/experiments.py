"""The paper's experiments A–D, as functions the scripts under ``examples/`` call.

Each experiment works in ``runs/experiments/<scale>/`` and shares what it can with the others: the
*base* run (cross-design reach demonstrations → PRISM → search with π_R, i.e. ``magic run``), the
searches, and the *targeted* policies π^T (PRISM trained on one design's demonstrations only). Every
step skips work already on disk, so a rerun after a kill resumes and a second experiment reuses the
first one's runs. Results go to ``docs/results/`` as ``<name>.json``, ``<name>.md`` and ``<name>.png``.
Both folders, and the PRISM every run trains, are fields of the :class:`Scale` that the scripts'
command line (:func:`parse_args`) returns and that the stages and outputs below take.

Every evaluation here runs on *held-out* episode seeds (from :data:`HELD_OUT_SEED`), so no policy is
scored on the initial states of its own demonstrations.
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
import tyro

from morphgym import LINKS, Morphology
from optimize.errors import OptimizeError
from optimize.evaluate import HELD_OUT_SEED, EvalConfig, EvalResult, evaluate, wilson_interval
from optimize.run_config import PAPER_PRISM, PRESETS, PROJECT_PRISM, RunConfig

ScaleName = Literal["tiny", "small", "medium", "paper"]  # the keys of SCALES
#: When this process began: a result's ``wall_s`` is the wall time of the script's invocation that
#: wrote it (a resumed script's covers only what it had left to do).
_STARTED = time.time()
#: The final evaluations' first episode seed by default: 10⁶ above the held-out episodes the
#: searches score (``Scale.eval_seed``).
FRESH_SEED = HELD_OUT_SEED + 1_000_000
#: ``project`` is what made π_R work (beyond the paper), ``paper`` the paper's PRISM (row 0).
PrismName = Literal["project", "paper"]
#: PRISM's configuration in every run of the experiments, as :meth:`RunConfig.updated` takes it.
PRISM_CONFIGS: dict[str, dict[str, Any]] = {"project": PROJECT_PRISM, "paper": PAPER_PRISM}


@dataclasses.dataclass(frozen=True)
class Scale:
    """The numbers of one scale of the experiments (everything else is the same code), and where
    its runs and results go and which PRISM they train (the command line's ``--runs``,
    ``--results`` and ``--prism``; :func:`parse_args`).

    The base run, and every other run's data and training, start from ``magic run``'s preset of
    the same name (:attr:`preset`); the fields here are what only the experiments have.
    """

    name: str  # of the scale and of its preset in optimize.run_config.PRESETS
    # final evaluations (π_R against π^T, designs against each other); the base run's top designs
    # are re-evaluated on as many
    eval_episodes: int
    # targeted policies π^T: demonstrations on one design only
    data_sizes: tuple[int, ...]  # experiment B; A uses the largest
    target_steps: int
    extra_designs: (
        int  # experiment A: random designs beside human and best, for the rank correlation
    )
    # experiment D: one policy on all four tasks, searched on reach and on the manipulation tasks
    multitask_episodes: int  # per task
    multitask_steps: int
    multitask_budget: int  # designs of each of D's two searches
    multitask_search_episodes: int
    # designs of each of C's two timed searches; None: the base run's search budget
    timed_budget: int | None = None
    # episodes per design of the reach searches, where they differ from the preset's (which has one
    # number for all its tasks); None: the preset's
    reach_search_episodes: int | None = None
    # the search settings of experiments A-C (the base run's π_R search and C's two searches)
    # where they differ from the preset's (optimize.run_config.SearchSettings fields)
    search: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    runs: Path = Path("runs/experiments")  # run folders: <runs>/<name>/... (see root)
    results: Path = Path("docs/results")  # tables and figures
    prism: PrismName = "project"  # PRISM's configuration in every run (PRISM_CONFIGS)
    # training seeds of every policy a finding compares (the run's seed, +1, …): the first
    # trains the searches' surrogate, each scores the final designs (seed_policies)
    train_seeds: int = 2
    # the first episode seed of the final evaluations: FRESH_SEED by default, episodes no search
    # saw (a search scores a design's episode k on seed HELD_OUT_SEED + seed + k, k < 10⁶); with
    # HELD_OUT_SEED (the default until 2026-12-21) a chosen design's rate is read on the episodes
    # it was chosen on
    eval_seed: int = FRESH_SEED
    # designs of each search an experiment runs beyond the base run's (C's two timed searches,
    # D's reach and manipulation searches) in place of the scale's (timed_search_budget,
    # multitask_search_budget); None: the scale's. A larger budget resumes a finished search where
    # it stopped; the base run's search (A's and B's design) keeps the scale's budget
    search_budget: int | None = None

    def __post_init__(self) -> None:
        if self.name not in PRESETS:
            raise OptimizeError(f"Scale: no preset {self.name!r}; valid: {sorted(PRESETS)}")
        if self.prism not in PRISM_CONFIGS:
            raise OptimizeError(f"Scale: prism {self.prism!r}; valid: {sorted(PRISM_CONFIGS)}")
        if self.train_seeds < 1:
            raise OptimizeError(f"Scale: train_seeds must be >= 1, got {self.train_seeds}")
        if self.eval_seed < HELD_OUT_SEED:
            raise OptimizeError(
                f"Scale: eval_seed must be >= {HELD_OUT_SEED} (the held-out episodes; below it "
                f"lie the demonstrations' seeds), got {self.eval_seed}"
            )
        for name in ("search_budget", "timed_budget"):
            budget = getattr(self, name)
            if budget is not None and budget < 1:
                raise OptimizeError(
                    f"Scale: {name} must be >= 1 design (or None: the scale's), got {budget}"
                )

    @property
    def timed_search_budget(self) -> int:
        """Designs of each of C's two timed searches: :attr:`search_budget` where given, else
        :attr:`timed_budget`, else the base run's search budget."""
        if self.search_budget is not None:
            return self.search_budget
        return self.base.search.budget if self.timed_budget is None else self.timed_budget

    @property
    def multitask_search_budget(self) -> int:
        """Designs of each of D's two searches: :attr:`search_budget` where given, else
        :attr:`multitask_budget`."""
        return self.multitask_budget if self.search_budget is None else self.search_budget

    @property
    def preset(self) -> RunConfig:
        """``magic run``'s preset of this name with :attr:`prism`'s PRISM."""
        return PRESETS[self.name].updated(**PRISM_CONFIGS[self.prism])

    @property
    def base(self) -> RunConfig:
        """The base run: the preset on reach, in ``root/base``, searched with π_R on reach."""
        preset = self.preset
        episodes = self.reach_search_episodes
        return preset.updated(
            out=self.root / "base",
            collect={"tasks": ("reach",)},
            search={
                "task": "reach",
                "episodes": preset.search.episodes if episodes is None else episodes,
                "top_k_episodes": self.eval_episodes,
                **self.search,
            },
        )

    @property
    def steps_factor(self) -> int:
        """How many times the steps of A–D's older tables the project's PRISM trains D's and the
        targeted policies below the paper's scale: 3, as the base run's steps grew 3× when π_R
        began to work on reach (the ``small`` preset's 10 000 became 30 000, for either PRISM)
        and as π_R's manipulation default at D's data (``examples/exp_onboard_manip.py``'s
        ``perturb-all-target-3x``, docs/results.md); 1 with the paper's PRISM and at the paper's
        scale, which keep those steps."""
        return 3 if self.prism == "project" and self.name != "paper" else 1

    @property
    def multitask_train_steps(self) -> int:
        """Experiment D's training steps: ``multitask_steps`` × :attr:`steps_factor` (the paper's
        PRISM's steps made D's tables before 2026-12-20)."""
        return self.multitask_steps * self.steps_factor

    @property
    def target_train_steps(self) -> int:
        """The targeted policies' training steps: ``target_steps`` × :attr:`steps_factor`, so that
        π^T on the largest data size passes over its data about as often as the base run's π_R
        over its own (at ``small``, 6000 × 64 samples: ~8 passes over 800 demonstrations' 49 k
        samples, π_R ~6 over 324 k; 2000 steps, A's and B's tables before 2026-12-21: ~2.6)."""
        return self.target_steps * self.steps_factor

    @property
    def workers(self) -> int:
        """Collection and evaluation workers."""
        return self.preset.collect.workers

    @property
    def image_size(self) -> int:
        """The onboard image side [px] of every run and evaluation."""
        return self.preset.collect.image_size

    def eval_config(self, mode: str) -> EvalConfig:
        """The final evaluations: ``eval_episodes`` held-out episodes from :attr:`eval_seed`."""
        return EvalConfig(
            mode=mode,  # type: ignore[arg-type]
            episodes=self.eval_episodes,
            seed=self.eval_seed,
            workers=self.workers,
            image_size=self.image_size,
        )

    @property
    def root(self) -> Path:
        """This scale's run folder: ``<runs>/<name>``, ``<runs>/<name>-paper-prism`` for the
        paper's PRISM (it trains other policies: they never share run folders with the default)."""
        suffix = "" if self.prism == "project" else f"-{self.prism}-prism"
        return self.runs / f"{self.name}{suffix}"


SCALES: dict[ScaleName, Scale] = {
    # Seconds: for the tests and a first look; the numbers mean nothing.
    "tiny": Scale(
        name="tiny",
        eval_episodes=4,
        data_sizes=(4, 8),
        target_steps=20,
        extra_designs=1,
        multitask_episodes=3,
        multitask_steps=20,
        multitask_budget=2,
        multitask_search_episodes=1,
    ),
    # What runs on a 2-core CPU in about an hour per experiment (docs/results.md).
    "small": Scale(
        name="small",
        eval_episodes=64,
        data_sizes=(50, 100, 200, 400, 800),
        target_steps=2000,
        extra_designs=2,
        multitask_episodes=300,
        multitask_steps=6000,
        # 12 until 2026-12-20, 40 until 2026-12-21: the manipulation search still rose late
        multitask_budget=120,
        multitask_search_episodes=8,
        # 60 designs (the preset's 20 until 2026-12-20, issue 13), each on 6 episodes first and
        # on all 24 only if it is in the best quarter then (optimize.pruning); C's two searches
        # 120 (60 until 2026-12-21: the π_R search still rose at design 59)
        search={"budget": 60, "pruner": "halving", "min_resource": 6, "reduction_factor": 4},
        timed_budget=120,
    ),
    # Twice small (experiment D: 1000 demonstrations a task), for ~2 h per experiment here;
    # sized from small's times, not yet run.
    "medium": Scale(
        name="medium",
        eval_episodes=128,
        data_sizes=(100, 200, 400, 800, 1600, 3200),
        target_steps=4000,
        extra_designs=4,
        multitask_episodes=1000,
        multitask_steps=12_000,
        multitask_budget=240,  # twice small's, as C's (80 until 2026-12-21)
        multitask_search_episodes=16,
        search={"budget": 120, "pruner": "halving", "min_resource": 8, "reduction_factor": 4},
        timed_budget=240,
    ),
    # The paper: 500k trajectories, 150² images, 1000 designs, 50 at once, 500 / 200 episodes.
    "paper": Scale(
        name="paper",
        eval_episodes=500,
        data_sizes=(250, 500, 1000, 2500, 5000, 10_000, 25_000),
        target_steps=200_000,
        extra_designs=8,
        multitask_episodes=125_000,
        multitask_steps=500_000,
        multitask_budget=1000,
        multitask_search_episodes=200,
        reach_search_episodes=500,
    ),
}


@dataclasses.dataclass(frozen=True)
class ExperimentArgs:
    """The experiment scripts' command line; :meth:`chosen` is the scale it names."""

    scale: Annotated[ScaleName, tyro.conf.arg(help="the scale of every run (SCALES)")] = "small"
    runs: Annotated[Path, tyro.conf.arg(help="run folders: <runs>/<scale>/...")] = Scale.runs
    results: Annotated[Path, tyro.conf.arg(help="tables and figures")] = Scale.results
    prism: Annotated[
        PrismName,
        tyro.conf.arg(
            help="project (target rotation, perturbed reach frames) or paper (the paper's PRISM; "
            "its runs go to <scale>-paper-prism/)"
        ),
    ] = Scale.prism
    train_seeds: Annotated[
        int,
        tyro.conf.arg(
            help="training seeds of every policy a finding compares (the first trains the "
            "searches' surrogate; each scores the final designs, pooled with Wilson intervals)"
        ),
    ] = Scale.train_seeds
    eval_seed: Annotated[
        int,
        tyro.conf.arg(
            help="first episode seed of the final evaluations (>= 1e6, held out from the "
            "demonstrations); the searches score episodes from 1e6, so the default 2e6 reads "
            "every final rate on episodes no search chose a design on, and 1e6 (the default "
            "until 2026-12-21) on the searches' own"
        ),
    ] = Scale.eval_seed
    search_budget: Annotated[
        int | None,
        tyro.conf.arg(
            help="designs of each search the script runs beyond the base run's (C's two, D's "
            "two); default: the scale's. A larger one resumes a finished search"
        ),
    ] = Scale.search_budget

    def chosen(self) -> Scale:
        """``SCALES[scale]`` with these run folders, result folder, PRISM, training seeds,
        evaluation seed and search budget."""
        return dataclasses.replace(
            SCALES[self.scale],
            runs=self.runs,
            results=self.results,
            prism=self.prism,
            train_seeds=self.train_seeds,
            eval_seed=self.eval_seed,
            search_budget=self.search_budget,
        )


def parse_args(doc: str | None, args: Sequence[str] | None = None) -> Scale:
    """The experiment scripts' command line (:class:`ExperimentArgs`; ``args``, by default
    ``sys.argv[1:]``) as the scale it names. ``--help`` shows ``doc``'s first paragraph."""
    description = (doc or "").split("\n\n")[0]
    return tyro.cli(ExperimentArgs, args=args, description=description).chosen()


# ----------------------------------------------------------------------------------- the stages
def base_run(scale: Scale) -> Path:
    """``magic run`` at this scale (reach): the cross-design policy and the π_R search."""
    from optimize.run import run

    cfg = scale.base
    run(cfg, stages=("collect", "train", "search"))
    return cfg.out


def train_or_resume(cfg: Any, dataset: Callable[[], Any], who: str) -> float:
    """Trains (or resumes) the PRISM run ``cfg`` (a ``PRISMConfig``) on ``dataset()``, which is made
    only when there is training to do; a finished run of another configuration is an error, never
    reused. Returns the run's training wall [s] as its ``metrics.jsonl`` recorded it."""
    from prism import Trainer, load_policy
    from prism.trainer import resumed_config

    done = False
    if (cfg.out / "checkpoint.pt").exists():
        saved = load_policy(cfg.out)
        resumed_config(saved.config, cfg)
        done = saved.step >= cfg.steps
    if not done:
        print(f"{who}: training {cfg.out} ({cfg.steps} steps)", flush=True)
        Trainer(cfg).fit(dataset())
    records = [json.loads(x) for x in (cfg.out / "metrics.jsonl").read_text().splitlines()]
    return max(r.get("time_s", 0.0) for r in records)


def seed_policies(scale: Scale, cfg: RunConfig) -> list[Path]:
    """The run ``cfg``'s policy for each of the scale's training seeds (``cfg.seed``, +1, …),
    all on ``cfg``'s data: ``<out>/policy`` (the run's own, trained by its stages before) and
    ``<out>/policy-s<seed>`` for the others, trained here or resumed."""
    from optimize.run import StageTimer, collect_stage, train_stage

    timer = StageTimer({})
    policies = [cfg.out / "policy"]
    if scale.train_seeds > 1:
        folders = collect_stage(cfg, timer)  # on disk already: skipped, named
        for seed in range(cfg.seed + 1, cfg.seed + scale.train_seeds):
            policies.append(train_stage(cfg, folders, timer, seed=seed))
    return policies


def search_designs(
    scale: Scale,
    policy: Path,
    out: Path,
    task: str,
    objective: str,
    budget: int,
    episodes: int,
    score: str = "success",
    **settings: Any,
) -> dict[str, Any]:
    """A search with ``policy`` (resumed if ``out`` holds one), run as the base run's search but for
    ``task``, ``objective``, ``budget``, ``episodes``, ``score`` and any other search
    ``settings`` (``top_k=3``, ``pruner="none"``); returns its ``best.json``."""
    from optimize.run import search_config
    from optimize.search import search

    best = out / "best.json"
    if best.exists():
        done = json.loads(best.read_text())
        if done["complete"] + (done.get("pruned") or 0) >= budget:  # pruned: finished too
            print(f"experiments: search in {out} already done, skipping")
            return done
    changed: dict[str, Any] = {
        "task": task,
        "objective": objective,
        "budget": budget,
        "episodes": episodes,
        "score": score,
        **settings,
    }
    return search(search_config(scale.base.updated(search=changed), policy, out))


def search_history(out: Path) -> dict[str, Any]:
    """The search in ``out`` (its ``best.json`` and study) design by design, in trial order: each
    finished design's value (``values``: None for one a pruner stopped, whose rate at fewer
    episodes is no value of the search's), the running best over the complete ones, the design
    count at its last rise, and whether it had flattened: the running best did not rise over the
    last third of the designs (``flattened``). With noisy values the running best creeps up by
    chance too, so a rise late says "not converged", and no rise is what a converged search looks
    like, not proof of one.

    How far it rose over the last third (``late_rise``) is set against ``noise``, a bound on the
    standard error of one design's value at the best's level v: sqrt(v (1 − v) / n) for a mean of
    n per-episode scores in [0, 1] (``episodes``: the search's full episodes a design, times its
    tasks; a mean over tasks of equal episodes has at most that variance too). ``flat_in_noise``:
    it flattened, or its late rise is below that bound, i.e. the running best no longer moves by
    more than one design's own noise, which a maximum over ever more noisy values keeps gaining."""
    import optuna

    from optimize.search import TASK_GROUPS, study_storage

    best = json.loads((out / "best.json").read_text())
    study = optuna.load_study(study_name=best["study"], storage=study_storage(out))
    states = optuna.trial.TrialState
    finished = [t for t in study.trials if t.state in (states.COMPLETE, states.PRUNED)]
    values = [
        float(t.value) if t.state == states.COMPLETE and t.value is not None else None
        for t in finished
    ]
    running: list[float | None] = []
    for v in values:
        last = running[-1] if running else None
        running.append(v if last is None else last if v is None else max(last, v))
    top = running[-1] if running else None
    last_rise = 1 + next((i for i, v in enumerate(running) if v == top), 0)
    flattened = top is not None and last_rise <= len(values) * 2 / 3
    episodes = best["config"]["episodes"] * len(TASK_GROUPS[best["task"]])
    cut = running[len(values) * 2 // 3 - 1] if len(values) >= 3 else None
    late_rise = None if top is None else top - (0.0 if cut is None else cut)
    noise = None if top is None else float(np.sqrt(top * (1 - top) / episodes))
    return {
        "designs": len(values),
        "complete": sum(v is not None for v in values),
        "values": values,
        "running_best": running,
        "last_rise": last_rise if top is not None else None,
        "flattened": flattened,
        "late_rise": late_rise,
        "episodes": episodes,
        "noise": noise,
        "flat_in_noise": flattened
        or (cut is not None and late_rise is not None and noise is not None and late_rise < noise),
        "score": best.get("score", "success"),
        "objective": best["objective"],
        "task": best["task"],
    }


def history_line(label: str, history: dict[str, Any]) -> str:
    """A sentence on a search's history (:func:`search_history`) for a result page."""
    if history["last_rise"] is None:
        return f"- {label}: no complete design."
    if history["flattened"]:
        verdict = "flattened (no rise over its last third)"
    else:  # a complete design: its late rise and noise are numbers
        below = "below" if history["flat_in_noise"] else "at least"
        verdict = (
            f"still rising in its last third by {history['late_rise']:.3f}, {below} one design's "
            f"standard error (<= {history['noise']:.3f} on its {history['episodes']} episodes): "
            + ("flat within the noise" if history["flat_in_noise"] else "not converged")
        )
    pruned = history["designs"] - history["complete"]
    stopped = f" ({pruned} stopped early by the pruner)" if pruned else ""
    return (
        f"- {label}: {history['designs']} designs{stopped}, best "
        f"{history['running_best'][-1]:.3f} ({history['score']}), last rise at design "
        f"{history['last_rise']}: {verdict}."
    )


def top_designs(
    searches: Mapping[str, dict[str, Any]],
) -> tuple[dict[str, list[dict[str, Any]]], list[str]]:
    """Each search's re-evaluated top designs (its ``best.json``'s ``top_k``) with their link
    lengths [cm], and the lines of a table of them beside the human design's, with the sum of the
    links after the torso (what "shorter links" is read from)."""
    rows = {
        group: [
            {
                "rank": i + 1,
                "trial": d["trial"],
                "value": d["value"],
                **{
                    f"{link} [cm]": v
                    for link, v in zip(
                        LINKS, lengths_cm(Morphology.from_any(d["morph"])), strict=True
                    )
                },
            }
            for i, d in enumerate(best["top_k"])
        ]
        for group, best in searches.items()
    }
    human = lengths_cm(Morphology.human())
    lines = [
        "Top designs of each search (re-evaluated on its top-k episodes), link lengths [cm]; "
        "after the torso: the sum of the links beyond it.",
        "",
        "| search | rank | trial | value | " + " | ".join(LINKS) + " | after the torso |",
        "|---|---|---|---|" + "---|" * (len(LINKS) + 1),
        *(
            f"| {group} | {d['rank']} | {d['trial']} | {d['value']:.3f} | "
            + " | ".join(f"{d[f'{link} [cm]']:.1f}" for link in LINKS)
            + f" | {sum(d[f'{link} [cm]'] for link in LINKS[1:]):.1f} |"
            for group, designs in rows.items()
            for d in designs
        ),
        f"| human | | | | {' | '.join(f'{v:.1f}' for v in human)} | {sum(human[1:]):.1f} |",
    ]
    return rows, lines


def best_design(best: dict[str, Any]) -> Morphology:
    """The design a search names: the first of its re-evaluated top k."""
    return Morphology.from_any(best["top_k"][0]["morph"])


def design_key(design: Morphology) -> str:
    """A folder name for a design: ``human``, or its deltas in mm (equal designs share runs)."""
    deltas = design.to_dict()
    if all(abs(v) < 5e-4 for v in deltas.values()):
        return "human"
    return "_".join(f"{k[:2]}{round(v * 1000):+d}" for k, v in deltas.items())


def targeted_policies(scale: Scale, design: Morphology, episodes: int) -> list[Path]:
    """π^T, one per training seed (:func:`seed_policies`): PRISM trained on ``episodes`` reach
    demonstrations of ``design`` alone (the same demonstrations for every seed)."""
    from optimize.run import StageTimer, collect_stage, train_stage

    cfg = scale.base.updated(
        out=scale.root / "targeted" / design_key(design) / f"n{episodes}",
        collect={"episodes": episodes, "morph": json.dumps(design.to_dict())},
        train={"steps": scale.target_train_steps},
    )
    timer = StageTimer({})
    folders = collect_stage(cfg, timer)
    train_stage(cfg, folders, timer)
    return seed_policies(scale, cfg)


def success(
    scale: Scale,
    policy: Path | None,
    design: Morphology,
    task: str = "reach",
    mode: str = "onboard",
) -> dict[str, Any]:
    """Success of ``policy`` on ``design`` over the scale's held-out evaluation episodes
    (:func:`rate_summary`), kept beside the policy by :func:`cached_evaluation` (keyed by design,
    task, mode and episodes), so a rerun that only redraws a figure does not evaluate again, and a
    retrained policy is evaluated afresh. The expert (``policy`` None) is evaluated every time.
    """
    config = scale.eval_config(mode)
    if policy is not None and (Path(policy) / "checkpoint.pt").exists():
        stem = f"{design_key(design)}_{task}"
        return cached_evaluation(
            Path(policy), design, task, config, stem, rate_summary, keys=("timed",)
        )
    path = None if policy is None else str(policy)
    return rate_summary(evaluate(path, design, task, config=config))


def pooled_success(
    scale: Scale,
    policies: Sequence[Path],
    design: Morphology,
    task: str = "reach",
    mode: str = "onboard",
) -> dict[str, Any]:
    """:func:`success` of each policy (one per training seed) on the same held-out episodes,
    pooled: the successes over all of them, the Wilson interval of that count (``ci95``), the
    timed rate's mean, and each seed's rate (``per_seed``)."""
    rows = [success(scale, p, design, task, mode) for p in policies]
    return pool(rows)


def pool(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Rate summaries (:func:`rate_summary`) of several policies as one: see
    :func:`pooled_success`."""
    wins = sum(round(r["success"] * r["episodes"]) for r in rows)
    n = sum(r["episodes"] for r in rows)
    lo, hi = wilson_interval(wins, n)
    return {
        "success": wins / n if n else 0.0,
        "ci95": [lo, hi],
        "episodes": n,
        "timed": float(np.mean([r.get("timed", float("nan")) for r in rows])),
        "per_seed": [r["success"] for r in rows],
    }


def separated(a: dict[str, Any], b: dict[str, Any]) -> bool:
    """Whether two rates' 95 % intervals (``ci95``) do not overlap: the only differences the
    result pages count as findings."""
    return bool(a["ci95"][0] > b["ci95"][1] or b["ci95"][0] > a["ci95"][1])


def rate_summary(result: EvalResult) -> dict[str, Any]:
    """An evaluation's success rate, its 95 % Wilson interval (``ci95``), its episodes and its
    timed rate (``EvalResult.timed_rate``)."""
    lo, hi = result.interval
    return {
        "success": result.success_rate,
        "ci95": [lo, hi],
        "episodes": len(result.successes),
        "timed": result.timed_rate,
    }


def cached_evaluation(
    policy: Path,
    design: Morphology,
    task: str,
    config: EvalConfig,
    stem: str,
    summary: Callable[[EvalResult], dict[str, Any]],
    keys: Sequence[str] = (),
) -> dict[str, Any]:
    """``summary`` of :func:`evaluate` of ``policy`` (a PRISM run, or an ensemble folder whose
    stamp is its members') on ``design`` and ``task``,
    kept beside the policy: ``<policy>/evals/<stem>_<mode>_<episodes>_<seed>.json`` (``stem`` names
    the design, and the task where there are several; ``_raw`` or ``_ema`` follows the mode when
    ``config.weights`` names them, ``_first`` when ``config.chunk_execute`` is ``first``,
    ``_m<m>`` for a ``config.chunk_m``), with the size and modification time of the policy's
    ``checkpoint.pt``. A later call for the same checkpoint reads the file back; one for a
    retrained policy evaluates afresh, and so does one whose kept summary lacks one of ``keys``
    (written before the summary had it).
    """
    from prism.policy import ensemble_members

    members = ensemble_members(policy)  # an ensemble's stamp is its members'
    files = [m if m.is_file() else m / "checkpoint.pt" for m in members or [policy]]
    stamps = [f.stat() for f in files]
    stamp: list[Any] = [[s.st_size, s.st_mtime_ns] for s in stamps]
    stamp = stamp if members else stamp[0]
    weights = "" if config.weights == "auto" else f"_{config.weights}"
    weights += "" if config.chunk_execute == "ensemble" else f"_{config.chunk_execute}"
    weights += "" if config.chunk_m is None else f"_m{config.chunk_m:g}"
    cache = policy / "evals" / f"{stem}_{config.mode}{weights}_{config.episodes}_{config.seed}.json"
    if cache.exists():
        saved = json.loads(cache.read_text())
        if saved.get("checkpoint") == stamp and all(k in saved["result"] for k in keys):
            return saved["result"]
    out = summary(evaluate(str(policy), design, task, config=config))
    cache.parent.mkdir(exist_ok=True)
    tmp = cache.with_suffix(".tmp")
    tmp.write_text(json.dumps({"checkpoint": stamp, "result": out}))
    tmp.replace(cache)
    return out


def occlusion(scale: Scale, design: Morphology, episodes: int = 8) -> dict[str, float | None]:
    """Per task, the share of the task target the design's own body hides from its onboard camera.

    ``magic inspect``'s occlusion rate over ``episodes`` expert episodes per task; its quality sheet
    (renders included) is kept in ``inspect/<design>/`` and reused.
    """
    from morphgym.inspection import InspectConfig, inspect

    out = scale.root / "inspect" / design_key(design)
    sheet_path = out / "sheet.json"
    if sheet_path.exists() and json.loads(sheet_path.read_text()).get("episodes") == episodes:
        sheet = json.loads(sheet_path.read_text())
    else:
        sheet = inspect(
            InspectConfig(
                morph=json.dumps(design.to_dict()),
                out=out,
                episodes=episodes,
                image_size=scale.image_size,
            )
        )
        sheet_path.write_text(json.dumps({**sheet, "episodes": episodes}, indent=2))
    return {task: row["occlusion_rate"] for task, row in sheet["tasks"].items()}


def random_designs(count: int, seed: int = 12345) -> list[Morphology]:
    """``count`` designs drawn uniformly from the delta ranges (Algorithm 1's distribution)."""
    rng = np.random.default_rng(seed)
    return [Morphology.sample(rng) for _ in range(count)]


# ----------------------------------------------------------------------------------- statistics
def spearman(x: Sequence[float], y: Sequence[float]) -> float:
    """Spearman's rank correlation (ties get their average rank); nan when a side is constant."""

    def ranks(values: Sequence[float]) -> np.ndarray:
        v = np.asarray(values, dtype=float)
        order = np.argsort(v, kind="stable")
        r = np.empty(len(v))
        r[order] = np.arange(len(v), dtype=float)
        for value in np.unique(v):  # average the ranks of ties
            tied = v == value
            r[tied] = r[tied].mean()
        return r

    if len(x) != len(y) or len(x) < 2:
        raise OptimizeError(
            f"spearman needs two sequences of the same length >= 2, got {len(x)}, {len(y)}"
        )
    rx, ry = ranks(x), ranks(y)
    if rx.std() == 0 or ry.std() == 0:
        return float("nan")
    return float(np.corrcoef(rx, ry)[0, 1])


def data_for(sizes: Sequence[int], rates: Sequence[float], target: float) -> float | None:
    """Demonstrations at which the curve ``rates`` over ``sizes`` first reaches ``target``,
    interpolated linearly in log(size); None when it never does."""
    if target <= 0:
        return None  # any curve "reaches" 0 %: no data figure to give
    for i, rate in enumerate(rates):
        if rate >= target:
            if i == 0:
                return float(sizes[0])
            lo, hi = rates[i - 1], rate
            t = (target - lo) / (hi - lo) if hi > lo else 1.0
            log_n = np.log(sizes[i - 1]) + t * (np.log(sizes[i]) - np.log(sizes[i - 1]))
            return float(np.exp(log_n))
    return None


# ----------------------------------------------------------------------------------- outputs
def write_result(
    name: str,
    scale: Scale,
    table: Iterable[dict[str, Any]],
    columns: Sequence[str],
    notes: Sequence[str] = (),
    **extra: Any,
) -> Path:
    """Writes ``<name>.json`` and ``<name>.md`` (a table, then ``notes``' lines) to
    ``scale.results`` (``docs/results/`` by default) and returns the md path."""
    rows = list(table)
    payload = {
        "experiment": name,
        "scale": dataclasses.asdict(scale)
        | {
            "base": dataclasses.asdict(scale.base),
            # the steps its policies trained, where the PRISM scales the fields above
            "target_train_steps": scale.target_train_steps,
            "multitask_train_steps": scale.multitask_train_steps,
        },
        "written": time.strftime("%Y-%m-%d %H:%M"),
        "wall_s": round(time.time() - _STARTED),
        "rows": rows,
        **extra,
    }
    lines = [
        f"| {' | '.join(columns)} |",
        f"|{'|'.join('---' for _ in columns)}|",
        *(f"| {' | '.join(_cell(row.get(c)) for c in columns)} |" for row in rows),
        *(["", *notes] if notes else []),
    ]
    return write_table(scale.results, name, payload, lines)


def write_table(folder: Path, name: str, payload: dict[str, Any], lines: Sequence[str]) -> Path:
    """Writes ``<name>.json`` (``payload``, every number) and ``<name>.md`` (``lines``, the
    table, also printed) to ``folder``; returns the md path."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / f"{name}.json").write_text(json.dumps(payload, indent=1, default=_jsonable))
    md = folder / f"{name}.md"
    md.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return md


def _cell(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.3f}"
    if (
        isinstance(value, list | tuple)
        and len(value) == 2
        and all(isinstance(v, float) for v in value)
    ):
        return f"{value[0]:.2f}–{value[1]:.2f}"
    return "" if value is None else str(value)


def _jsonable(value: Any) -> Any:
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


def fmt_design(design: Morphology) -> str:
    """Link deltas in cm, the non-zero ones only (``human`` when none)."""
    parts = [f"{k} {v * 100:+.1f}" for k, v in design.to_dict().items() if abs(v) > 5e-4]
    return ", ".join(parts) if parts else "human"


def lengths_cm(design: Morphology) -> list[float]:
    """Link lengths [cm] in ``LINKS`` order."""
    lengths = design.lengths()
    return [lengths[k] * 100 for k in LINKS]


def save_figure(name: str, scale: Scale, fig: Any) -> Path:
    """Saves a matplotlib ``Figure`` as ``<name>.png`` in ``scale.results`` (``docs/results/``)."""
    scale.results.mkdir(parents=True, exist_ok=True)
    path = scale.results / f"{name}.png"
    fig.savefig(path, dpi=110, bbox_inches="tight")
    print(f"experiments: wrote {path}")
    return path


def design_bars(
    name: str,
    scale: Scale,
    rows: Sequence[dict[str, Any]],
    series: dict[str, tuple[str, str]],
    title: str,
    width: float,
) -> Path:
    """Saves ``<name>.png`` (:func:`save_figure`): reach success per design (the rows'
    ``design``), one bar per series with its 95 % interval; ``series`` maps a bar's label to the
    rows' columns of its rate and its interval. ``width`` [in] of the figure, ``title`` above it."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, 3.6))
    ax = fig.add_subplot()
    grouped_bars(
        ax,
        [r["design"] for r in rows],
        {label: [r[rate] for r in rows] for label, (rate, _) in series.items()},
        {label: [r[ci] for r in rows] for label, (_, ci) in series.items()},
    )
    ax.set_ylabel(f"reach success ({episodes_label(scale)})")
    ax.set_ylim(0, 1.05)
    ax.set_title(title)
    return save_figure(name, scale, fig)


def episodes_label(scale: Scale) -> str:
    """What a pooled rate of the scale is out of: ``64 held-out episodes × 2 seeds``."""
    seeds = f" × {scale.train_seeds} seeds" if scale.train_seeds > 1 else ""
    return f"{scale.eval_episodes} held-out episodes{seeds}"


def history_figure(name: str, scale: Scale, histories: dict[str, dict[str, Any]]) -> Path:
    """Saves ``<name>_searches.png``: each search's value per design (dots) and its running best
    (a step line) against the designs evaluated, and over the last third a dotted line one design's
    standard error below the final best (:func:`search_history`'s ``noise``)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.5, 3.6))
    ax = fig.add_subplot()
    for i, (label, h) in enumerate(histories.items()):
        x = np.arange(1, h["designs"] + 1)
        values = np.array([np.nan if v is None else v for v in h["values"]], dtype=float)
        best = np.array([np.nan if v is None else v for v in h["running_best"]], dtype=float)
        ax.plot(x, values, "o", color=f"C{i}", alpha=0.35, ms=3)
        state = (
            "flattened"
            if h["flattened"]
            else "flat within the noise"
            if h["flat_in_noise"]
            else "still rising"
        )
        ax.step(x, best, where="post", color=f"C{i}", label=f"{label} ({state})")
        if h["noise"] is not None and h["designs"] >= 3:
            top, start = h["running_best"][-1], h["designs"] * 2 // 3
            ax.hlines(top - h["noise"], start, h["designs"], colors=f"C{i}", linestyles=":")
    ax.set_xlabel("designs evaluated (pruned ones: no dot); dotted: best − one standard error")
    ax.set_ylabel("value (dots), running best (line)")
    ax.set_title(f"searches, scale {scale.name!r}")
    ax.legend(fontsize=8, loc="center left")  # the dotted lines lie at the lower right
    return save_figure(f"{name}_searches", scale, fig)


def grouped_bars(
    ax: Any,
    groups: Sequence[str],
    series: dict[str, Sequence[float]],
    errors: dict[str, Sequence[tuple[float, float]]] | None = None,
) -> None:
    """Bars per group, one colour per series; ``errors`` are (low, high) intervals per bar."""
    width = 0.8 / len(series)
    x = np.arange(len(groups))
    for i, (label, values) in enumerate(series.items()):
        pos = x - 0.4 + width * (i + 0.5)
        yerr = None
        if errors and label in errors:
            lo_hi = np.asarray(errors[label], dtype=float)
            v = np.asarray(values, dtype=float)
            yerr = np.vstack([v - lo_hi[:, 0], lo_hi[:, 1] - v]).clip(min=0)
        ax.bar(pos, values, width, label=label, yerr=yerr, capsize=3)
    ax.set_xticks(x, groups)
    ax.legend()
