"""Experiment A — surrogate fidelity: π_R (one policy for every design) against targeted policies π^T.

π^T is PRISM trained on demonstrations of one design only. The paper finds a 14.44 % gap between π_R
and π^T on the human design and < 1 % on the optimised one. Here: the gap on the human design, on
the best design of the π_R search, and on a few random designs, and Spearman's rank correlation
between the surrogate (π_R) and the targeted scores over all of them.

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
    best = X.best_design(json.loads((base / "search" / "best.json").read_text()))
    if X.design_key(best) == "human":
        print("experiments: the π_R search named the human design itself (a flat surrogate)")
    designs = {"human": Morphology.human(), "best": best}
    designs |= {f"random {i}": d for i, d in enumerate(X.random_designs(scale.extra_designs))}
    n = max(scale.data_sizes)
    rows = []
    for name, design in designs.items():
        targeted = X.targeted_policy(scale, design, n)
        surrogate = X.success(scale, base / "policy", design)
        target = X.success(scale, targeted, design)
        rows.append(
            {
                "design": name,
                "deltas [cm]": X.fmt_design(design),
                "π_R": surrogate["success"],
                "π_R 95 % CI": surrogate["ci95"],
                "π^T": target["success"],
                "π^T 95 % CI": target["ci95"],
                "gap π^T − π_R": target["success"] - surrogate["success"],
                "morph": design.to_dict(),
            }
        )
    rho = X.spearman([r["π_R"] for r in rows], [r["π^T"] for r in rows])
    X.write_result(
        NAME,
        scale,
        rows,
        ["design", "deltas [cm]", "π_R", "π_R 95 % CI", "π^T", "π^T 95 % CI", "gap π^T − π_R"],
        spearman=rho,
        targeted_demonstrations=n,
        surrogate_demonstrations=scale.base.collect.episodes,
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


if __name__ == "__main__":
    main()
