"""The experiments' statistics: pooled success rates over training seeds with Wilson intervals,
whether two rates are apart, a search's history against its noise, rank correlation and the data a
learning curve needs to reach a rate.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from optimize.errors import OptimizeError
from optimize.evaluate import EvalResult, wilson_interval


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


def pool(rows: Sequence[Mapping[str, Any]], per_row: bool = True) -> dict[str, Any]:
    """Several evaluations' rates (each row's ``success`` of its ``episodes``: a
    :func:`rate_summary`) as one: the rate of all their successes over all their episodes
    (``success``), the 95 % Wilson interval of that count (``ci95``) and the episodes; with
    ``per_row`` also the mean of the rows' timed rates (``timed``) and each row's rate
    (``per_seed``: :func:`pooled_success` pools one policy per training seed)."""
    wins = sum(round(r["success"] * r["episodes"]) for r in rows)
    n = sum(r["episodes"] for r in rows)
    lo, hi = wilson_interval(wins, n)
    pooled: dict[str, Any] = {"success": wins / n if n else 0.0, "ci95": [lo, hi], "episodes": n}
    if per_row:
        pooled["timed"] = float(np.mean([r.get("timed", float("nan")) for r in rows]))
        pooled["per_seed"] = [r["success"] for r in rows]
    return pooled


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
