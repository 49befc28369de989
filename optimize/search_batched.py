"""The search on the warp backend: Optuna asks for a batch of designs, one batch of worlds scores them.

With ``--eval.backend warp`` the search's ``--parallel K`` is the number of designs per batch: the
loop asks Optuna for K trials at once (the TPE sampler's constant liar keeps them apart, as for K
processes), and each rung of episodes of every still-running trial of the batch is one call of
:func:`optimize.evaluate_warp.evaluate_designs` — K designs × the rung's episodes as worlds. After
each rung the pruner may stop some; the survivors run the next rung together; a finished batch is
refilled with new trials. Trials are told as they end, so a killed run loses no told trial and a
rerun resumes as the process loop's does.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING

import optuna

from morphgym import Morphology
from optimize.design_space import suggest
from optimize.pruning import Progress, owner

if TYPE_CHECKING:
    from optimize.evaluate import EvalResult
    from optimize.search import SearchConfig, _Loop


def rung_results(
    cfg: SearchConfig, batch: list[Progress], first: int, stop: int
) -> list[dict[str, EvalResult]]:
    """Episodes ``first … stop - 1`` of every design of ``batch``, per task, as one batch of
    worlds per task (episode ``k`` from seed ``cfg.eval.seed + k``, as the process loop's)."""
    from optimize.evaluate_warp import evaluate_designs
    from optimize.search import TASK_GROUPS

    eval_cfg = dataclasses.replace(cfg.eval, episodes=stop - first, seed=cfg.eval.seed + first)
    designs = [Morphology.from_any(p.deltas) for p in batch]
    policy = None if cfg.policy is None else str(cfg.policy)
    out: list[dict[str, EvalResult]] = [{} for _ in batch]
    for task in TASK_GROUPS[cfg.task]:
        for row, result in zip(
            out, evaluate_designs(policy, designs, task, eval_cfg, cfg.eval.device)
        ):
            row[task] = result
    return out


def run_batched(loop: _Loop, resumed: list[Progress], todo: int) -> None:
    """:meth:`optimize.search._Loop.run` for the warp backend: batches of ``cfg.parallel``
    designs, each rung of a batch's live trials one evaluation."""
    cfg, study = loop.cfg, loop.study
    waiting = list(resumed)
    for p in resumed:
        loop.live[p.trial.number] = p
    try:
        while todo > 0 or waiting:
            batch, waiting = waiting[: cfg.parallel], waiting[cfg.parallel :]
            while todo > 0 and len(batch) < cfg.parallel:
                trial = study.ask()
                trial.set_user_attr("owner", owner())
                p = Progress(trial, suggest(trial, cfg.design), score=cfg.score)
                loop.live[trial.number] = p
                batch.append(p)
                todo -= 1
            _run_batch(loop, batch)
    except BaseException:
        from optimize.pruning import release

        release(p.trial for p in loop.live.values())
        raise
    finally:
        loop.bar.close()


def _run_batch(loop: _Loop, batch: list[Progress]) -> None:
    """Runs the rungs of ``batch`` (trials may stand at different rungs after a resume)."""
    live = [p for p in batch if p.episodes == 0 or not loop._stopped(p)]
    while live:
        finished = [p for p in live if p.episodes >= loop.rungs[-1]]
        for p in finished:
            loop._tell(p, optuna.trial.TrialState.COMPLETE)
        live = [p for p in live if p not in finished]
        if not live:
            return
        first = min(p.episodes for p in live)  # the laggards' rung first
        group = [p for p in live if p.episodes == first]
        stop = next(r for r in loop.rungs if r > first)
        try:
            results = rung_results(loop.cfg, group, first, stop)
        except Exception as exc:  # a failed batch fails its trials, as a failed job fails one
            import traceback

            for p in group:
                p.trial.set_user_attr("error", "".join(traceback.format_exception(exc))[-2000:])
                loop._tell(p, optuna.trial.TrialState.FAIL)
            live = [p for p in live if p not in group]
            continue
        for p, result in zip(group, results, strict=True):
            p.add(result)
            if p.episodes < loop.rungs[-1]:
                p.record_rung(first)
                if loop._stopped(p):
                    live.remove(p)
