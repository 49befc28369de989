"""Experiment A — surrogate fidelity: π_R (one policy for every design) against targeted policies π^T.

π^T is PRISM trained on demonstrations of one design only. The paper finds a 14.44 % gap between π_R
and π^T on the human design and < 1 % on the optimised one. Here: the gap on the human design, on
the best design of the π_R search, and on a few random designs, and Spearman's rank correlation
between the surrogate (π_R) and the targeted scores over all of them. Each policy is trained with
``--train-seeds`` seeds, and each rate pools them (Wilson intervals); a gap counts where the
intervals separate.

    python examples/exp_a_surrogate_fidelity.py --scale small    # docs/results/a_surrogate_fidelity.*
"""

from __future__ import annotations

import json

from morphgym import Morphology
from optimize import experiments as X

NAME = "a_surrogate_fidelity"


def main() -> None:
    scale = X.parse_args(__doc__)

    base = X.base_run(scale)
    surrogates = X.seed_policies(scale, scale.base)
    history = X.search_history(base / "search")
    best = X.best_design(json.loads((base / "search" / "best.json").read_text()))
    if X.design_key(best) == "human":
        print("experiments: the π_R search named the human design itself (a flat surrogate)")
    designs = {"human": Morphology.human(), "best": best}
    designs |= {f"random {i}": d for i, d in enumerate(X.random_designs(scale.extra_designs))}
    n = max(scale.data_sizes)
    rows = []
    for name, design in designs.items():
        targeted = X.targeted_policies(scale, design, n)
        surrogate = X.pooled_success(scale, surrogates, design)
        target = X.pooled_success(scale, targeted, design)
        rows.append(
            {
                "design": name,
                "deltas [cm]": X.fmt_design(design),
                "π_R": surrogate["success"],
                "π_R 95 % CI": surrogate["ci95"],
                "π_R per seed": surrogate["per_seed"],
                "π^T": target["success"],
                "π^T 95 % CI": target["ci95"],
                "π^T per seed": target["per_seed"],
                "gap π^T − π_R": target["success"] - surrogate["success"],
                "apart": "yes" if X.separated(surrogate, target) else "no",
                "morph": design.to_dict(),
            }
        )
    rho = X.spearman([r["π_R"] for r in rows], [r["π^T"] for r in rows])
    notes = [
        f"Pooled over {scale.train_seeds} training seed(s) per policy, {scale.eval_episodes} "
        "held-out episodes each; *apart*: the two intervals do not overlap.",
        f"Spearman rank correlation π_R vs π^T over {len(rows)} designs: {rho:.2f}.",
        X.history_line("the π_R search", history),
    ]
    X.write_result(
        NAME,
        scale,
        rows,
        [
            "design",
            "deltas [cm]",
            "π_R",
            "π_R 95 % CI",
            "π^T",
            "π^T 95 % CI",
            "gap π^T − π_R",
            "apart",
        ],
        notes=notes,
        spearman=rho,
        targeted_demonstrations=n,
        surrogate_demonstrations=scale.base.collect.episodes,
        train_seeds=scale.train_seeds,
        searches={"π_R search": history},
    )
    print(f"Spearman rank correlation π_R vs π^T over {len(rows)} designs: {rho:.2f}")

    X.design_bars(
        NAME,
        scale,
        rows,
        {"π_R (all designs)": ("π_R", "π_R 95 % CI"), "π^T (this design)": ("π^T", "π^T 95 % CI")},
        f"A. surrogate fidelity, scale {scale.name!r}: Spearman ρ = {rho:.2f}",
        width=1.6 * len(rows) + 2,
    )
    X.history_figure(NAME, scale, {"π_R search": history})


if __name__ == "__main__":
    main()
