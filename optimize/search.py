"""The morphology search: Optuna maximises the surrogate success rate over the seven link deltas.

The human-expert design is always the first trial (the baseline). Up to ``parallel`` trials are
evaluated at once, each in its own process (with ``--eval.backend warp``: as one batch of worlds,
``optimize.search_batched``), and told as each finishes, so a killed run loses no finished trial and
a rerun resumes the study (and the trials the killed run left RUNNING on this host). With a pruner, a
design is evaluated in rungs of paired episodes and stopped once the pruner says so
(``optimize.pruning``). The storage: Optuna's journal file in the output folder (several processes
safe), or an RDB URL that many machines share."""

from __future__ import annotations

import concurrent.futures as cf
import dataclasses
import functools
import json
import os
import sys
import time
import traceback
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Annotated, Any, Literal, cast

import numpy as np
import optuna
import optuna.storages.journal
import tyro
from tqdm import tqdm

from morphgym import TASKS, Morphology
from morphgym.workers import WorkerPool
from optimize.design_space import DESIGNS, Design, baseline, check_policy_design, suggest
from optimize.errors import SearchError
from optimize.evaluate import HELD_OUT_SEED, SCORES, EvalConfig, EvalResult, Score, evaluate
from optimize.pruning import (
    Evaluator,
    Progress,
    adopt,
    is_orphan,
    make_pruner,
    owner,
    release,
    rung_schedule,
    stored_results,
    total_env_steps,
)

#: The tasks a design is scored on, by ``--task`` (from the task table, in its order).
TASK_GROUPS: dict[str, tuple[str, ...]] = {
    "reach": ("reach",),
    "manipulation": tuple(task for task in TASKS if task != "reach"),
    "all": TASKS,
}
Objective = Callable[[Morphology], float]
PRUNERS = ("none", "halving", "hyperband")


@dataclasses.dataclass(frozen=True)
class SearchConfig:
    """Search link deltas that maximise the surrogate success rate."""

    policy: Annotated[Path | None, tyro.conf.arg(help="PRISM run or checkpoint (π_R / π_P)")] = None
    task: Annotated[
        Literal["reach", "manipulation", "all"], tyro.conf.arg(help="tasks averaged per design")
    ] = "reach"
    objective: Annotated[
        Literal["onboard", "privileged", "expert"],
        tyro.conf.arg(help="π_R (paper), π_P (experiment C) or the scripted expert (no policy)"),
    ] = "onboard"
    score: Annotated[
        Score,
        tyro.conf.arg(
            help="success (the paper's success rate) or timed (that rate averaged over every "
            "step budget 1…200: a success at step t counts (201 − t)/200)"
        ),
    ] = "success"
    budget: Annotated[int, tyro.conf.arg(help="designs evaluated in total")] = 20
    parallel: Annotated[
        int, tyro.conf.arg(help="designs evaluated at once (processes; warp: designs per batch)")
    ] = 1
    design: Annotated[
        Design, tyro.conf.arg(help="what varies: links (paper), camera (on human links), both")
    ] = "links"
    sampler: Annotated[
        Literal["tpe", "gp", "cmaes", "random", "vizier"],
        tyro.conf.arg(help="Optuna sampler (vizier: OSS Vizier, extra morphgym[vizier])"),
    ] = "tpe"
    episodes: Annotated[
        int, tyro.conf.arg(help="seeded episodes per design and task (a pruner's last rung)")
    ] = 20
    pruner: Annotated[
        Literal["none", "halving", "hyperband"],
        tyro.conf.arg(help="stop poor designs early: successive halving or Hyperband (Optuna's)"),
    ] = "none"
    min_resource: Annotated[
        int, tyro.conf.arg(help="episodes per task of a pruner's first rung")
    ] = 4
    reduction_factor: Annotated[
        int,
        tyro.conf.arg(help="rung k has min_resource * reduction_factor^k episodes; 1/that go on"),
    ] = 4
    top_k: Annotated[int, tyro.conf.arg(help="best designs re-evaluated before naming one")] = 3
    top_k_episodes: Annotated[int, tyro.conf.arg(help="episodes of the re-evaluation")] = 60
    storage: Annotated[
        str | None, tyro.conf.arg(help="Optuna storage URL; default: journal file in --out")
    ] = None
    study: Annotated[str, tyro.conf.arg(help="study name")] = "magic"
    out: Annotated[Path, tyro.conf.arg(help="output folder")] = Path("runs/search")
    seed: Annotated[
        int,
        tyro.conf.arg(help="sampler seed; episodes start at seed + 1e6 (held out from collection)"),
    ] = 0
    eval: Annotated[
        EvalConfig,
        tyro.conf.arg(
            help="how episodes run; mode: --objective, episodes, first seed 1e6 + --seed"
        ),
    ] = dataclasses.field(default_factory=EvalConfig)

    def __post_init__(self) -> None:
        if (self.policy is None) != (self.objective == "expert"):
            raise SearchError(
                "--policy is needed for objectives onboard/privileged, and not for expert"
            )
        for name in ("budget", "parallel", "episodes", "min_resource", "top_k_episodes"):
            if getattr(self, name) < 1:
                raise SearchError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.reduction_factor < 2:
            raise SearchError(f"reduction_factor must be >= 2, got {self.reduction_factor}")
        for name, valid in (("score", SCORES), ("pruner", PRUNERS), ("design", DESIGNS)):
            if getattr(self, name) not in valid:
                raise SearchError(f"{name} {getattr(self, name)!r} is not one of {list(valid)}")
        # What a design is scored on is the search's own: the objective's branch on its held-out
        # seeds. Set, not checked, so that a replaced objective or seed carries into ``eval``.
        seed, mode = HELD_OUT_SEED + self.seed, self.objective
        scored = dataclasses.replace(self.eval, mode=mode, episodes=self.episodes, seed=seed)
        object.__setattr__(self, "eval", scored)

    @property
    def rungs(self) -> tuple[int, ...]:
        """Cumulative episodes per task after each rung (``(episodes,)`` without a pruner)."""
        return rung_schedule(self.pruner, self.episodes, self.min_resource, self.reduction_factor)

    def to_stored(self) -> dict[str, Any]:
        """The config as the study keeps it (its user attribute ``config``, JSON): the fields,
        ``eval`` nested, the policy as an absolute path; not ``storage``, whose URL may hold a
        password, nor ``out``."""
        policy = None if self.policy is None else str(self.policy.resolve())
        fields = dataclasses.asdict(self) | {"policy": policy}
        return {k: v for k, v in fields.items() if k not in ("storage", "out")}

    @classmethod
    def from_stored(cls, stored: Mapping[str, Any], **fields: Any) -> SearchConfig:
        """The config a study keeps (:meth:`to_stored`) with ``fields`` replaced.

        Reads both forms: ``eval`` nested, and the flat one of studies before 2026-12-17 (the
        evaluation settings at the top), which load to the same config. A key of neither (another
        version's) is left out; ``policy`` and ``out`` become paths.

        Raises:
            SearchError: the fields make no valid config (an onboard objective without a policy, …).
            EvaluationError: the ``eval`` fields make no valid :class:`EvalConfig`.
        """
        known = {f.name for f in dataclasses.fields(cls)} - {"eval"}
        evaluation = {f.name for f in dataclasses.fields(EvalConfig)}
        given = {**stored, **fields}
        flat = {k: v for k, v in given.items() if k in evaluation - known}  # the older form
        nested = {k: v for k, v in {**flat, **(given.get("eval") or {})}.items() if k in evaluation}
        direct = {k: v for k, v in given.items() if k in known}
        for name in ("policy", "out"):
            if direct.get(name) is not None:
                direct[name] = Path(direct[name])
        return cls(**direct, eval=EvalConfig(**nested))


def make_sampler(name: str, seed: int) -> optuna.samplers.BaseSampler:
    """The seeded sampler ``name``.

    TPE runs with the constant liar (Optuna's default, said here because ``--parallel`` relies on
    it): each running trial counts as the worst value so far, so designs asked while others are
    still evaluated are drawn away from those, not onto the same point.
    """
    samplers = {
        "tpe": lambda: optuna.samplers.TPESampler(
            seed=seed, n_startup_trials=5, constant_liar=True
        ),
        "gp": lambda: optuna.samplers.GPSampler(seed=seed),
        "cmaes": lambda: optuna.samplers.CmaEsSampler(seed=seed),
        "random": lambda: optuna.samplers.RandomSampler(seed=seed),
        "vizier": lambda: _vizier_sampler(seed),
    }
    if name not in samplers:
        raise SearchError(f"unknown sampler {name!r}; valid samplers are {sorted(samplers)}")
    return samplers[name]()


def _vizier_sampler(seed: int) -> optuna.samplers.BaseSampler:
    from optimize.vizier_sampler import VizierSampler  # lazy: OSS Vizier is an optional extra

    return VizierSampler("DEFAULT", seed=seed)


def study_storage(out: Path, storage: str | None = None) -> optuna.storages.BaseStorage:
    """A search's Optuna storage: the URL ``storage``, or the journal file ``study.journal`` in
    its output folder ``out`` (``--storage`` and ``--out``; the report opens it too).

    Raises:
        SearchError: the URL does not parse, names an SQLite file in a missing folder, or cannot
            be opened (no driver, no server); the message shows the URL without its password.
    """
    if storage is not None:
        return _rdb_storage(storage)
    backend = optuna.storages.journal.JournalFileBackend(str(out / "study.journal"))
    return optuna.storages.JournalStorage(backend)


def _rdb_storage(url: str) -> optuna.storages.RDBStorage:
    # Lazy: SQLAlchemy is only needed for a storage URL, and Optuna itself imports it lazily.
    import sqlalchemy

    try:
        parsed = sqlalchemy.engine.make_url(url)
    except sqlalchemy.exc.ArgumentError:
        raise SearchError(
            f"storage {url!r} is not a database URL; expected e.g. sqlite:///runs/search/study.db "
            "or postgresql://user@host/db"
        ) from None
    shown = parsed.render_as_string(hide_password=True)
    if parsed.get_backend_name() == "sqlite" and parsed.database not in (None, "", ":memory:"):
        folder = Path(parsed.database).parent
        if not folder.is_dir():
            raise SearchError(
                f"storage {shown!r}: the folder {str(folder)!r} of its database file does not "
                "exist; create it or choose another path"
            )
    try:
        return optuna.storages.RDBStorage(url)
    except (sqlalchemy.exc.SQLAlchemyError, ImportError) as exc:
        reason = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        raise SearchError(f"storage {shown!r} cannot be opened: {reason}") from None


def open_study(cfg: SearchConfig) -> optuna.Study:
    """Creates or loads the study named ``cfg.study`` in its storage.

    Raises:
        SearchError: the storage cannot be opened (see :func:`study_storage`).
    """
    cfg.out.mkdir(parents=True, exist_ok=True)
    study = optuna.create_study(
        study_name=cfg.study,
        storage=study_storage(cfg.out, cfg.storage),
        direction="maximize",
        sampler=make_sampler(cfg.sampler, cfg.seed),
        pruner=make_pruner(cfg.pruner, cfg.episodes, cfg.min_resource, cfg.reduction_factor),
        load_if_exists=True,
    )
    if n := len(study.trials):
        # A sampler seeded as the first run was would draw its random designs again (the random
        # sampler, TPE's start-up trials): a resumed study's sampler is seeded by its trials too.
        seed = int(np.random.SeedSequence([cfg.seed, n]).generate_state(1)[0])
        study.sampler = make_sampler(cfg.sampler, seed)
    return study


def surrogate_episodes(
    cfg: SearchConfig, morph: Morphology, task: str, first: int, episodes: int
) -> EvalResult:
    """The configured policy (or expert) on episodes ``first … first + episodes - 1`` of a design.

    Episode ``k`` is seed ``HELD_OUT_SEED + cfg.seed + k`` for every design, whichever rung asks.
    """
    return evaluate(
        None if cfg.policy is None else str(cfg.policy),
        morph,
        task,
        episodes,
        cfg.eval.seed + first,
        config=cfg.eval,
    )


def surrogate_results(
    cfg: SearchConfig,
    morph: Morphology,
    episodes: int,
    evaluator: Evaluator | None = None,
    first: int = 0,
) -> dict[str, EvalResult]:
    """Per task, the configured policy (or ``evaluator``) on episodes ``first …`` of one design."""
    run = evaluator or functools.partial(surrogate_episodes, cfg)
    return {task: run(morph, task, first, episodes) for task in TASK_GROUPS[cfg.task]}


def _rung(
    cfg: SearchConfig,
    deltas: dict[str, float],
    first: int,
    stop: int,
    evaluator: Evaluator | None,
    objective: Objective | None,
) -> dict[str, EvalResult] | float:
    """One job of the pool: episodes ``first … stop - 1`` of a design, or ``objective``'s value."""
    morph = Morphology.from_any(deltas)
    if objective is not None:
        return float(objective(morph))
    return surrogate_results(cfg, morph, stop - first, evaluator, first)


def search(
    cfg: SearchConfig, objective: Objective | None = None, evaluator: Evaluator | None = None
) -> dict[str, Any]:
    """Runs (or resumes) the study to ``cfg.budget`` finished trials; returns the best designs.

    ``objective`` replaces the surrogate by a function of the design (tests, cheap objectives; no
    episodes, so no pruner); ``evaluator`` replaces the episodes' evaluator (see
    :data:`optimize.pruning.Evaluator`). Either must be picklable when ``parallel > 1``.

    Raises:
        SearchError: the policy path is missing or unreadable (before the study opens), the
            storage cannot be opened, ``objective`` is given with a pruner, or no trial of the
            study completed (``best.json`` is still written; the message holds the first failed
            trial's error).
    """
    study = run_study(cfg, objective, evaluator)
    summary = summarize(cfg, study, objective, evaluator)
    if summary["complete"] == 0:
        raise SearchError(_no_trial_completed(cfg, study))
    return summary


def run_study(
    cfg: SearchConfig, objective: Objective | None = None, evaluator: Evaluator | None = None
) -> optuna.Study:
    """The trials of :func:`search` without its top-k re-evaluation; returns the study."""
    if objective is not None and (evaluator is not None or cfg.pruner != "none"):
        raise SearchError("an objective replaces the episodes: it takes no evaluator nor pruner")
    if cfg.policy is not None:
        _check_policy(cfg.policy)
        check_policy_design(cfg.policy, cfg.design)
    study = open_study(cfg)
    _check_same_values(cfg, study)
    study.set_user_attr("config", cfg.to_stored())  # how the report re-evaluates and replays
    if not study.trials:
        study.enqueue_trial(baseline(cfg.design), user_attrs={"baseline": "human"})
    finished = [t for t in study.trials if t.state.is_finished()]
    room = max(cfg.budget - len(finished), 0)
    orphans = [t for t in study.trials if is_orphan(t)][:room]
    resumed = []
    for frozen in orphans:
        trial = adopt(study, frozen)
        if trial is not None:
            results, reported = stored_results(frozen), frozen.last_step or 0
            resumed.append(
                Progress(trial, suggest(trial, cfg.design), results, reported, cfg.score)
            )
    todo = room - len(resumed)
    if finished or resumed:
        print(
            f"search: resuming study {cfg.study!r}, {len(finished)} trial(s) done, "
            f"{len(resumed)} interrupted one(s) picked up, {todo} to go"
        )
    if cfg.pruner != "none":
        print(f"search: pruner {cfg.pruner}, rungs of {' → '.join(map(str, cfg.rungs))} episodes")
    _Loop(cfg, study, objective, evaluator, len(finished)).run(resumed, todo)
    return study


class _Loop:
    """Keeps up to ``cfg.parallel`` trials in flight, one rung (a pool job) per trial at a time."""

    def __init__(
        self,
        cfg: SearchConfig,
        study: optuna.Study,
        objective: Objective | None,
        evaluator: Evaluator | None,
        finished: int,
    ) -> None:
        self.cfg, self.study, self.objective, self.evaluator = cfg, study, objective, evaluator
        self.rungs = cfg.rungs
        self.running: dict[cf.Future, tuple[Progress, int]] = {}
        self.live: dict[int, Progress] = {}  # claimed and not told: released if the loop dies
        self.bar = tqdm(
            total=cfg.budget, initial=finished, desc=f"search {cfg.task}", unit="design"
        )
        self.t0 = time.perf_counter()

    def run(self, resumed: list[Progress], todo: int) -> None:
        cfg = self.cfg
        if cfg.eval.backend == "warp" and self.objective is None and self.evaluator is None:
            from optimize.search_batched import run_batched  # designs × episodes as worlds

            return run_batched(self, resumed, todo)
        pool = WorkerPool(cfg.parallel)  # one design at a time: in this process
        try:
            with pool:
                for p in resumed:
                    self.live[p.trial.number] = p
                    if p.episodes == 0 or not self._stopped(p):
                        self._next(pool, p)
                while todo > 0 or self.running:
                    while todo > 0 and len(self.running) < cfg.parallel:
                        trial = self.study.ask()
                        trial.set_user_attr("owner", owner())
                        p = Progress(trial, suggest(trial, cfg.design), score=cfg.score)
                        self.live[trial.number] = p
                        self._next(pool, p)
                        todo -= 1
                    done, _ = cf.wait(list(self.running), return_when=cf.FIRST_COMPLETED)
                    for future in done:
                        p, first = self.running.pop(future)
                        self._rung_done(pool, p, first, future)
        except BaseException:
            release(p.trial for p in self.live.values())
            raise
        finally:
            self.bar.close()

    def _next(self, pool: WorkerPool, p: Progress) -> None:
        """Submits the next rung of ``p``, or tells it complete when it has all its episodes."""
        if p.episodes >= self.rungs[-1]:
            self._tell(p, optuna.trial.TrialState.COMPLETE)
            return
        stop = next(r for r in self.rungs if r > p.episodes)
        args = (self.cfg, p.deltas, p.episodes, stop, self.evaluator, self.objective)
        self.running[pool.submit(_rung, *args)] = (p, p.episodes)

    def _rung_done(self, pool: WorkerPool, p: Progress, first: int, future: cf.Future) -> None:
        try:
            result = future.result()
        except Exception as exc:
            p.trial.set_user_attr("error", "".join(traceback.format_exception(exc))[-2000:])
            self._tell(p, optuna.trial.TrialState.FAIL)
            return
        if isinstance(result, float):  # an objective: no episodes
            self._tell(p, optuna.trial.TrialState.COMPLETE, result)
            return
        p.add(result)
        if p.episodes < self.rungs[-1]:
            p.record_rung(first)
            if self._stopped(p):
                return
        self._next(pool, p)

    def _stopped(self, p: Progress) -> bool:
        """Reports ``p``'s running success (ties broken by speed) at its episodes; tells it PRUNED
        if the pruner says so."""
        if p.reported != p.episodes:
            p.trial.report(p.rung_value, step=p.episodes)
            p.reported = p.episodes
        if not p.trial.should_prune():
            return False
        self._tell(p, optuna.trial.TrialState.PRUNED)
        return True

    def _tell(
        self, p: Progress, state: optuna.trial.TrialState, value: float | None = None
    ) -> None:
        """Tells ``p``'s end; a complete or pruned trial keeps what it measured, as the report reads it."""
        if state != optuna.trial.TrialState.FAIL:
            p.trial.set_user_attr("per_task", {t: r.success_rate for t, r in p.results.items()})
            p.trial.set_user_attr("diagnostics", {t: r.diagnostics() for t, r in p.results.items()})
            if p.results:
                p.record_cost()
        if state == optuna.trial.TrialState.COMPLETE:
            self.study.tell(p.trial, p.value if value is None else value)
        else:
            self.study.tell(p.trial, state=state)
        del self.live[p.trial.number]
        self.bar.update()
        trials = self.study.get_trials(deepcopy=False)
        complete = [
            t.value
            for t in trials
            if t.state == optuna.trial.TrialState.COMPLETE and t.value is not None
        ]
        pruned = sum(t.state == optuna.trial.TrialState.PRUNED for t in trials)
        self.bar.set_postfix(
            best=f"{max(complete):.3f}" if complete else "nan",
            designs_per_min=f"{self.bar.n / ((time.perf_counter() - self.t0) / 60):.1f}",
            **({"pruned": pruned} if self.cfg.pruner != "none" else {}),
        )


def _check_same_values(cfg: SearchConfig, study: optuna.Study) -> None:
    """A resumed study's trials must have been scored as ``cfg`` scores them: the same tasks,
    branch and score (a study kept before ``score`` existed scored ``success``)."""
    stored = study.user_attrs.get("config")
    if not stored or not study.trials:
        return
    defaults = {"score": "success"}
    for name in ("task", "objective", "score"):
        was, now = stored.get(name, defaults.get(name)), getattr(cfg, name)
        if was is not None and was != now:
            raise SearchError(
                f"the study {cfg.study!r} in {cfg.out} was searched with --{name} {was}, not "
                f"{now}: its trials' values would mix two objectives; choose another --out "
                f"(or --study), or search with --{name} {was}"
            )


def _check_policy(path: Path) -> None:
    """Refuses a missing or unreadable policy before the study opens: every trial would fail on it."""
    expected = "pass a PRISM run folder or checkpoint file (the --out of magic train)"
    if not path.exists():
        raise SearchError(f"policy {str(path)!r} does not exist; {expected}")
    if not os.access(path, os.R_OK | (os.X_OK if path.is_dir() else 0)):
        raise SearchError(f"policy {str(path)!r} is not readable by this user; {expected}")


def _no_trial_completed(cfg: SearchConfig, study: optuna.Study) -> str:
    """One line on a study whose finished trials all failed: how many, and the first one's error."""
    failed = [t for t in study.trials if t.state == optuna.trial.TrialState.FAIL]
    if not failed:
        return f"study {cfg.study!r} has no complete trial and no failed one ({len(study.trials)} trials)"
    error = failed[0].user_attrs.get("error", "").strip()
    cause = error.splitlines()[-1] if error else "no error recorded"
    return (
        f"all {len(failed)} trial(s) of study {cfg.study!r} failed; trial {failed[0].number} "
        f"raised {cause} (full traceback: the trial's user attribute 'error')"
    )


def summarize(
    cfg: SearchConfig,
    study: optuna.Study,
    objective: Objective | None = None,
    evaluator: Evaluator | None = None,
) -> dict[str, Any]:
    """Re-evaluates the top-k designs with more episodes and writes ``best.json``."""
    complete = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    # A COMPLETE trial of a single-objective study always has a value.
    complete.sort(key=lambda t: cast(float, t.value), reverse=True)
    human = next((t for t in complete if t.user_attrs.get("baseline") == "human"), None)
    rows, top_k_steps = [], 0
    for trial in complete[: cfg.top_k]:
        morph = Morphology.from_any(trial.params)
        diagnostics: dict[str, Any] = {}
        if objective is None:
            results = surrogate_results(cfg, morph, cfg.top_k_episodes, evaluator)
            per_task = {t: r.success_rate for t, r in results.items()}
            diagnostics = {t: r.diagnostics() for t, r in results.items()}
            value = float(np.mean([r.rate(cfg.score) for r in results.values()]))
            top_k_steps += sum(sum(r.steps) for r in results.values())
        else:
            per_task, value = {}, float(objective(morph))
        rows.append(
            {
                "trial": trial.number,
                "search_value": trial.value,
                "value": value,
                "per_task": per_task,
                "diagnostics": diagnostics,
                "morph": morph.design_dict(),  # the mount too, where it moved
                "lengths": morph.lengths(),
            }
        )
    rows.sort(key=lambda r: r["value"], reverse=True)
    summary = {
        "study": cfg.study,
        "config": cfg.to_stored(),  # SearchConfig.from_stored reads it back
        "task": cfg.task,
        "objective": cfg.objective,
        "score": cfg.score,
        "trials": len(study.trials),
        "complete": len(complete),
        "failed": sum(t.state == optuna.trial.TrialState.FAIL for t in study.trials),
        "pruned": sum(t.state == optuna.trial.TrialState.PRUNED for t in study.trials),
        "env_steps": total_env_steps(study),
        "top_k_env_steps": top_k_steps,
        "human": None
        if human is None
        else {
            "trial": human.number,
            "value": human.value,
            "per_task": human.user_attrs.get("per_task", {}),
            "diagnostics": human.user_attrs.get("diagnostics", {}),
        },
        "top_k": rows,
        "best": rows[0] if rows else None,
    }
    (cfg.out / "best.json").write_text(json.dumps(summary, indent=2))
    if rows:
        print(
            f"search: best design {rows[0]['morph']} scores {rows[0]['value']:.3f}"
            + (f" (human {human.value:.3f})" if human else "")
        )
    return summary


def main(argv: list[str] | None = None) -> int:
    cfg = tyro.cli(SearchConfig, args=argv, prog="magic optimize")
    try:
        search(cfg)
    except SearchError as exc:
        print(f"magic optimize: error: {exc}", file=sys.stderr)
        return 2
    return 0
