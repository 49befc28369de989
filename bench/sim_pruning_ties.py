"""Why ties matter to successive halving: a simulation with Optuna's pruner and no env.

40 designs with success rates drawn from Beta(6, 2) (mean 0.75), 64 paired episodes each
(successes in 20–59 steps, failures 200), pruned in rungs 4 → 16 → 64 with η = 4 as
``magic optimize --pruner halving`` does, with the rate reported as it is (ties) or with the
project's tie-break by speed (``optimize.pruning.TIE_BREAK``). Speed is drawn independently of
the rate here, so the tie-break is no better than a coin: a worst case for the chosen design.
Printed, averaged over 30 draws: env steps against a flat evaluation of all 64 episodes, designs
complete, and the true success rate of the design each search would pick (the best 64-episode
estimate) next to the best design's.

    python bench/sim_pruning_ties.py      # ~10 s
"""

from __future__ import annotations

import numpy as np
import optuna

from optimize.pruning import TIE_BREAK

RUNGS, ETA, DESIGNS, DRAWS = (4, 16, 64), 4, 40, 30


def run(tie_break: bool, seed: int) -> tuple[float, int, float, float, float]:
    rng = np.random.default_rng(seed)
    p = rng.beta(6, 2, size=DESIGNS)
    wins = rng.random((DESIGNS, RUNGS[-1])) < p[:, None]
    steps = np.where(wins, rng.integers(20, 60, wins.shape), 200)
    study = optuna.create_study(
        direction="maximize",
        pruner=optuna.pruners.SuccessiveHalvingPruner(min_resource=RUNGS[0], reduction_factor=ETA),
        sampler=optuna.samplers.RandomSampler(seed),
    )
    cost, complete = 0, []
    for i in range(DESIGNS):
        trial = study.ask()
        for rung in RUNGS[:-1]:
            rate = wins[i, :rung].mean()
            speed = np.where(wins[i, :rung], 1 - steps[i, :rung] / 200, 0).mean()
            trial.report(rate + (TIE_BREAK * speed if tie_break else 0.0), step=rung)
            if trial.should_prune():
                cost += steps[i, :rung].sum()
                study.tell(trial, state=optuna.trial.TrialState.PRUNED)
                break
        else:
            cost += steps[i].sum()
            complete.append(i)
            study.tell(trial, wins[i].mean())
    chosen = complete[int(np.argmax(wins[complete].mean(1)))]
    flat_choice = int(np.argmax(wins.mean(1)))
    return cost / steps.sum(), len(complete), p[flat_choice], p[chosen], p.max()


def main() -> None:
    optuna.logging.set_verbosity(optuna.logging.ERROR)
    print("| rung values | steps / flat | complete | flat's pick | pruned's pick | best |")
    print("|---|---|---|---|---|---|")
    for tie_break in (False, True):
        rows = np.array([run(tie_break, s) for s in range(DRAWS)]).mean(0)
        name = "ties broken by speed" if tie_break else "rates (ties)"
        print(
            f"| {name} | {rows[0]:.3f} | {rows[1]:.1f} | "
            + " | ".join(f"{x:.3f}" for x in rows[2:])
            + " |"
        )


if __name__ == "__main__":
    main()
