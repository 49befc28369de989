"""The experiments' scales: the numbers of each (:class:`Scale`, :data:`SCALES`) and the scripts'
command line (:func:`parse_args`), which returns the scale it names.

Each experiment works in ``runs/experiments/<scale>/`` (:attr:`Scale.root`) and writes its results to
``docs/results/`` (:attr:`Scale.results`); the base run and every other run start from ``magic run``'s
preset of the scale's name.

How a script gets its scale: experiments A–D (``examples/exp_{a,b,c,d}_*.py``) call
:func:`parse_args`, which returns ``SCALES[--scale]`` with the command line's folders, PRISM and
seeds. The onboard scripts (``examples/exp_onboard_reach.py``, ``exp_onboard_manip.py``) keep their
own ``SCALES``, values of the same :class:`Scale` made from these with their own sizes
(:meth:`Scale.resized`: an arm trains on ``preset.collect.episodes`` demonstrations a task for
``preset.train.steps``), and :func:`~optimize.experiments.onboard.chosen_scale` applies their
command line.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Annotated, Any, Literal

import tyro

from optimize.app.config import RunConfig
from optimize.app.presets import PAPER_PRISM, PRESETS, PROJECT_PRISM
from optimize.errors import OptimizeError
from optimize.evaluate import HELD_OUT_SEED, EvalConfig

ScaleName = Literal["tiny", "small", "medium", "paper"]  # the keys of SCALES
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

    name: str  # of the scale and of its preset in optimize.app.presets.PRESETS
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
    # where they differ from the preset's (optimize.app.config.SearchSettings fields)
    search: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    runs: Path = Path("runs/experiments")  # run folders: <runs>/<name>/... (see root)
    results: Path = Path("docs/results")  # tables and figures
    prism: PrismName = "project"  # PRISM's configuration in every run (PRISM_CONFIGS)
    # training seeds of every policy a finding compares (the run's seed, +1, …): the first
    # trains the searches' surrogate, each scores the final designs (seed_policies)
    train_seeds: int = 2
    # the first episode seed of the final evaluations: FRESH_SEED by default, episodes no search
    # saw (a search scores a design's episode k on seed HELD_OUT_SEED + seed + k, k < 10⁶); with
    # HELD_OUT_SEED a chosen design's rate is read on the episodes it was chosen on, a selection
    # effect
    eval_seed: int = FRESH_SEED
    # designs of each search an experiment runs beyond the base run's (C's two timed searches,
    # D's reach and manipulation searches) in place of the scale's (timed_search_budget,
    # multitask_search_budget); None: the scale's. A larger budget resumes a finished search where
    # it stopped; the base run's search (A's and B's design) keeps the scale's budget
    search_budget: int | None = None
    # RunConfig.updated fields over the preset, applied in order (resized): the onboard scripts'
    # own demonstrations, steps, image side and workers; none at the scales of A-D
    run: tuple[Mapping[str, Any], ...] = ()
    # rollouts per task of a DAgger round (examples/exp_onboard_manip.py's *-dagger arms)
    dagger_episodes: int = 128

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
        """``magic run``'s preset of this name with :attr:`prism`'s PRISM and :attr:`run`'s
        fields."""
        preset = PRESETS[self.name].updated(**PRISM_CONFIGS[self.prism])
        for fields in self.run:
            preset = preset.updated(**fields)
        return preset

    def resized(self, **fields: Any) -> Scale:
        """This scale with ``fields`` (as :meth:`RunConfig.updated` takes them: ``collect={"episodes":
        8}``) over its preset's, after those of :attr:`run`."""
        return dataclasses.replace(self, run=(*self.run, fields))

    @property
    def base(self) -> RunConfig:
        """The base run: the preset on reach, in ``root/base``, searched with π_R on reach."""
        preset = self.preset
        episodes = self.reach_search_episodes
        return preset.updated(
            out=self.root / "base",
            tasks=("reach",),
            search={
                "task": "reach",
                "episodes": preset.search.episodes if episodes is None else episodes,
                "top_k_episodes": self.eval_episodes,
                **self.search,
            },
        )

    @property
    def steps_factor(self) -> int:
        """How many times its scale's ``target_steps`` and ``multitask_steps`` the project's PRISM
        trains below the paper's scale: 3, as π_R needs 3× the steps to see on reach (the
        ``small`` preset trains 30 000) and on the manipulation tasks at D's data
        (``examples/exp_onboard_manip.py``'s ``perturb-all-target-3x``,
        docs/notebook/onboard-manipulation.md); 1 with the paper's PRISM and at the paper's
        scale."""
        return 3 if self.prism == "project" and self.name != "paper" else 1

    @property
    def multitask_train_steps(self) -> int:
        """Experiment D's training steps: ``multitask_steps`` × :attr:`steps_factor`."""
        return self.multitask_steps * self.steps_factor

    @property
    def target_train_steps(self) -> int:
        """The targeted policies' training steps: ``target_steps`` × :attr:`steps_factor`, so that
        π^T on the largest data size passes over its data about as often as the base run's π_R
        over its own (at ``small``, 6000 × 64 samples: ~8 passes over 800 demonstrations' 49 k
        samples, π_R ~6 over 324 k; with 2000 steps, ~2.6)."""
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
        # 120 designs: with 12 and 40 the manipulation search still rose late
        multitask_budget=120,
        multitask_search_episodes=8,
        # 60 designs, each on 6 episodes first and on all 24 only if it is in the best quarter
        # then (optimize.pruning); C's two searches 120 (with 60 the π_R search still rose at
        # design 59)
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
        multitask_budget=240,  # twice small's, as C's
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
            "every final rate on episodes no search chose a design on, and 1e6 on the "
            "searches' own"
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
