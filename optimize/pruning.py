"""Multi-fidelity evaluation: paired episodes are the resource of Optuna's pruners.

A design is evaluated in *rungs* of cumulative paired episodes, e.g. 16 → 64 → 256 → 500 per task:
each rung evaluates only the episodes the previous one lacks (episode *k* is always seed
``HELD_OUT_SEED + seed + k``, for every design), reports the running success rate at
``step = episodes so far`` and asks the pruner whether to go on. The rungs are
``min_resource · reduction_factor^k`` below ``episodes``, then ``episodes``: exactly the steps at
which Optuna's successive-halving and Hyperband pruners decide, so no rung is evaluated for nothing.

What a trial stores (user attributes), so that a killed study resumes without repeating a finished
rung: ``rung_<stop>`` per finished rung short of the last (its episodes, outcome by outcome),
``episodes`` (episodes per task so far), ``env_steps`` (env steps over all tasks so far) and
``owner`` (host and pid of the search process that evaluates it, ``None`` once it let go).
"""

from __future__ import annotations

import dataclasses
import os
import socket
from collections.abc import Callable, Iterable
from typing import Any, Literal

import numpy as np
import optuna

from morphgym import Morphology
from optimize.errors import SearchError
from optimize.evaluate import EvalResult

Pruner = Literal["none", "halving", "hyperband"]
#: ``(design, task, first episode, episodes) -> EvalResult`` on episodes ``first … first + n - 1``.
Evaluator = Callable[[Morphology, str, int, int], EvalResult]
_RUNG = "rung_"
#: Weight of the speed in a rung's reported value: a tie-break, far below any difference in rates.
TIE_BREAK = 1e-6


def rung_schedule(
    pruner: Pruner, episodes: int, min_resource: int, reduction_factor: int
) -> tuple[int, ...]:
    """Cumulative episodes per task after each rung: ``(episodes,)`` without a pruner."""
    if pruner == "none":
        return (episodes,)
    rungs, r = [], min_resource
    while r < episodes:
        rungs.append(r)
        r *= reduction_factor
    return (*rungs, episodes)


def make_pruner(
    pruner: Pruner, episodes: int, min_resource: int, reduction_factor: int
) -> optuna.pruners.BasePruner:
    """Optuna's pruner for ``pruner``, with episodes per task as its resource."""
    if pruner == "none":
        return optuna.pruners.NopPruner()
    if pruner == "halving":
        return optuna.pruners.SuccessiveHalvingPruner(
            min_resource=min_resource, reduction_factor=reduction_factor
        )
    if pruner == "hyperband":
        return optuna.pruners.HyperbandPruner(
            min_resource=min_resource,
            max_resource=max(episodes, min_resource),
            reduction_factor=reduction_factor,
        )
    raise SearchError(
        f"unknown pruner {pruner!r}; valid pruners are ['none', 'halving', 'hyperband']"
    )


# ---------------------------------------------------------------------------- results of rungs
def merge(first: EvalResult | None, more: EvalResult) -> EvalResult:
    """``first`` followed by the episodes of ``more`` (same task, design and mode)."""
    if first is None:
        return more
    return dataclasses.replace(
        first,
        seeds=first.seeds + more.seeds,
        successes=first.successes + more.successes,
        steps=first.steps + more.steps,
        final=first.final + more.final,
        smallest=first.smallest + more.smallest,
    )


def _columns(rows: tuple[dict[str, float], ...]) -> dict[str, list[float | None]]:
    keys = sorted({k for row in rows for k in row})
    return {k: [row.get(k) for row in rows] for k in keys}


def _rows(columns: dict[str, list[float | None]], n: int) -> tuple[dict[str, float], ...]:
    return tuple(
        {k: v for k, col in columns.items() if (v := col[i]) is not None} for i in range(n)
    )


def to_record(result: EvalResult) -> dict[str, Any]:
    """``result`` as JSON for a user attribute: episode by episode, the terms as columns."""
    return {
        "task": result.task,
        "morph": list(result.morph),
        "mode": result.mode,
        "seeds": list(result.seeds),
        "successes": "".join("1" if s else "0" for s in result.successes),
        "steps": list(result.steps),
        "final": _columns(result.final),
        "smallest": _columns(result.smallest),
    }


def from_record(record: dict[str, Any]) -> EvalResult:
    """The :class:`EvalResult` that :func:`to_record` wrote."""
    n = len(record["seeds"])
    return EvalResult(
        task=record["task"],
        morph=tuple(record["morph"]),
        mode=record["mode"],
        seeds=tuple(record["seeds"]),
        successes=tuple(c == "1" for c in record["successes"]),
        steps=tuple(record["steps"]),
        final=_rows(record["final"], n),
        smallest=_rows(record["smallest"], n),
    )


@dataclasses.dataclass
class Progress:
    """A trial being evaluated: its design and the cumulative results of its finished rungs."""

    trial: optuna.Trial
    deltas: dict[str, float]
    results: dict[str, EvalResult] = dataclasses.field(default_factory=dict)
    reported: int = 0
    """Episodes per task at the last ``trial.report`` (0: none yet)."""
    score: str = "success"
    """What an episode scores (``SearchConfig.score``): ``success`` or ``timed``."""

    @property
    def episodes(self) -> int:
        """Episodes per task evaluated so far."""
        return min((len(r.seeds) for r in self.results.values()), default=0)

    @property
    def env_steps(self) -> int:
        """Env steps over all tasks so far."""
        return sum(sum(r.steps) for r in self.results.values())

    @property
    def value(self) -> float:
        """The running surrogate: mean over the tasks of the success rate so far (with
        ``score="timed"``, of the timed rate: ``EvalResult.timed_rate``)."""
        return float(np.mean([r.rate(self.score) for r in self.results.values()]))

    @property
    def speed(self) -> float:
        """Mean over the tasks of the timed rate (``EvalResult.timed_rate``): how soon the
        successes came, 0 for failures."""
        return float(np.mean([r.timed_rate for r in self.results.values()]))

    @property
    def rung_value(self) -> float:
        """What the pruner compares at a rung: :attr:`value`, ties broken by :attr:`speed`.

        A rung of a few episodes leaves many designs at the same success rate (4 of 4, say), and
        Optuna's successive halving promotes every design that ties the top quantile, so ties
        would carry most designs to the last rung. ``TIE_BREAK · speed`` (below 10⁻⁶) orders
        them by how fast they succeed, and never reorders two different success rates.
        """
        return self.value + TIE_BREAK * self.speed

    def add(self, results: dict[str, EvalResult]) -> None:
        self.results = {t: merge(self.results.get(t), r) for t, r in results.items()}

    def record_rung(self, first: int) -> None:
        """Stores the rung that ended at ``self.episodes`` (it began at episode ``first``)."""
        stop = self.episodes
        rung = {
            "first": first,
            "stop": stop,
            "per_task": {t: to_record(_slice(r, first, stop)) for t, r in self.results.items()},
        }
        self.trial.set_user_attr(f"{_RUNG}{stop}", rung)
        self.record_cost()

    def record_cost(self) -> None:
        self.trial.set_user_attr("episodes", self.episodes)
        self.trial.set_user_attr("env_steps", self.env_steps)


def _slice(result: EvalResult, first: int, stop: int) -> EvalResult:
    """Episodes ``first … stop - 1`` (by position) of ``result``."""
    s = slice(first, stop)
    return dataclasses.replace(
        result,
        seeds=result.seeds[s],
        successes=result.successes[s],
        steps=result.steps[s],
        final=result.final[s],
        smallest=result.smallest[s],
    )


def stored_results(trial: optuna.trial.FrozenTrial) -> dict[str, EvalResult]:
    """The cumulative results of the finished rungs a trial stored (the contiguous ones from 0)."""
    rungs = sorted(
        (v for k, v in trial.user_attrs.items() if k.startswith(_RUNG)), key=lambda r: r["stop"]
    )
    results: dict[str, EvalResult] = {}
    done = 0
    for rung in rungs:
        if rung["first"] != done:
            break
        results = {
            t: merge(results.get(t), from_record(rec)) for t, rec in rung["per_task"].items()
        }
        done = rung["stop"]
    return results


# ---------------------------------------------------------------------------- who evaluates a trial
def owner() -> dict[str, Any]:
    """This search process, as a trial's ``owner``."""
    return {"host": socket.gethostname(), "pid": os.getpid()}


def is_orphan(trial: optuna.trial.FrozenTrial) -> bool:
    """A RUNNING trial nobody evaluates: released by its search, or its process on this host died.

    A trial of another host, of a live process, or without an ``owner`` (written before owners were
    recorded) is not: it stays RUNNING and does not count as finished, as before.
    """
    if trial.state != optuna.trial.TrialState.RUNNING or "owner" not in trial.user_attrs:
        return False
    who = trial.user_attrs["owner"]
    if who is None:
        return True
    if who.get("host") != socket.gethostname() or who.get("pid") in (None, os.getpid()):
        return False
    try:
        os.kill(int(who["pid"]), 0)
    except ProcessLookupError:
        return True
    except PermissionError:  # alive, another user's
        return False
    return False


def adopt(study: optuna.Study, trial: optuna.trial.FrozenTrial) -> optuna.Trial | None:
    """Takes over an orphaned trial; ``None`` when another process took it at the same time.

    Optuna's ask-and-tell has no call that reopens a RUNNING trial, but a ``Trial`` built on its
    storage id reports, prunes and is told like the one ``study.ask()`` returned.
    """
    live = optuna.Trial(study, trial._trial_id)
    me = owner()
    live.set_user_attr("owner", me)
    return live if live.user_attrs.get("owner") == me else None


def release(trials: Iterable[optuna.Trial]) -> None:
    """Lets go of trials this search will not finish, so that the next search adopts them."""
    for trial in trials:
        try:
            trial.set_user_attr("owner", None)
        except Exception:  # the storage itself may be what failed; the trials then stay RUNNING
            pass


# ---------------------------------------------------------------------------- what a study spent
def trial_costs(study: optuna.Study) -> list[dict[str, Any]]:
    """Per trial: number, state, value, episodes per task and env steps it spent."""
    return [
        {
            "trial": t.number,
            "state": t.state.name.lower(),
            "value": t.value,
            "episodes": t.user_attrs.get("episodes"),
            "env_steps": t.user_attrs.get("env_steps"),
        }
        for t in study.trials
    ]


def total_env_steps(study: optuna.Study) -> int:
    """Env steps of every trial of the study (finished rungs of failed and running ones included)."""
    return sum(c["env_steps"] or 0 for c in trial_costs(study))


def cost_lines(study: optuna.Study, tasks: tuple[str, ...]) -> list[str]:
    """The report's section on what the search spent: per rung reached, then per trial."""
    costs = trial_costs(study)
    if all(c["episodes"] is None for c in costs):
        return []
    by_stop: dict[int, dict[str, int]] = {}
    for c in costs:
        if c["episodes"] is not None:
            row = by_stop.setdefault(c["episodes"], {})
            row[c["state"]] = row.get(c["state"], 0) + 1
    states = sorted({c["state"] for c in costs if c["episodes"] is not None})
    steps = total_env_steps(study)
    episodes = sum(c["episodes"] or 0 for c in costs) * len(tasks)
    lines = [
        "## What the search spent",
        "",
        f"{steps:,} env steps in {episodes:,} episodes ({', '.join(tasks)}) over "
        f"{len(costs)} trials; a pruned trial stopped after the episodes it shows.",
        "",
        "| episodes per task | " + " | ".join(states) + " |",
        "|---|" + "---|" * len(states),
    ]
    for stop in sorted(by_stop):
        lines.append(
            f"| {stop} | " + " | ".join(str(by_stop[stop].get(s, 0)) for s in states) + " |"
        )
    lines += [
        "",
        "<details><summary>per trial</summary>",
        "",
        "| trial | state | value | episodes per task | env steps |",
        "|---|---|---|---|---|",
    ]
    for c in costs:
        value = "—" if c["value"] is None else f"{c['value']:.3f}"
        n = "—" if c["episodes"] is None else str(c["episodes"])
        s = "—" if c["env_steps"] is None else f"{c['env_steps']:,}"
        lines.append(f"| {c['trial']} | {c['state']} | {value} | {n} | {s} |")
    return [*lines, "", "</details>"]
