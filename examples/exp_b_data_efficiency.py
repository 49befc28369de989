"""Experiment B — optimised vs human design: targeted policies trained from scratch with more and more data.

For the human design and the best design of the π_R search, π^T (PRISM on that design's
demonstrations alone) is trained on each of the scale's data sizes and scored on held-out episodes.
The paper: +18.95 % success at equal data, and 25× less data for equal success, for the optimised
design. Each π^T is trained with ``--train-seeds`` seeds on the same demonstrations, and each point
pools them (Wilson intervals); a gap at a data size counts where the two intervals separate.
The table also gives each design's reach occlusion rate (`magic inspect`): the share of the goal
that its own body hides from its head camera over 8 expert episodes.

    python examples/exp_b_data_efficiency.py --scale small    # docs/results/b_data_efficiency.*
"""

from __future__ import annotations

import json

import numpy as np
from matplotlib.figure import Figure

from morphgym import Morphology
from optimize import experiments as X

NAME = "b_data_efficiency"


def main() -> None:
    scale = X.parse_args(__doc__)

    base = X.base_run(scale)
    designs = {
        "human": Morphology.human(),
        "best": X.best_design(json.loads((base / "search" / "best.json").read_text())),
    }
    if X.design_key(designs["best"]) == "human":
        print("experiments: the π_R search named the human design itself; both curves are one")
    sizes = list(scale.data_sizes)
    rows, curves = [], {}
    for name, design in designs.items():
        curves[name] = []
        hidden = X.occlusion(scale, design)["reach"]  # what its head camera cannot see
        for n in sizes:
            result = X.pooled_success(scale, X.targeted_policies(scale, design, n), design)
            curves[name].append(result)
            rows.append(
                {
                    "design": name,
                    "demonstrations": n,
                    "π^T success": result["success"],
                    "95 % CI": result["ci95"],
                    "per seed": result["per_seed"],
                    "deltas [cm]": X.fmt_design(design),
                    "goal occluded": hidden,
                }
            )
    human = [r["success"] for r in curves["human"]]
    best = [r["success"] for r in curves["best"]]
    gain = float(np.mean(np.subtract(best, human)))
    needed = X.data_for(sizes, best, human[-1])
    ratio = sizes[-1] / needed if needed else None
    # where the human design's own curve first reaches its last rate: it may stop rising before
    # the largest size, and the ratio against that size is the conservative one
    plateau = X.data_for(sizes, human, human[-1])
    ratio_at_plateau = plateau / needed if needed and plateau else None
    apart = [
        n
        for n, h, b in zip(sizes, curves["human"], curves["best"], strict=True)
        if X.separated(h, b)
    ]
    notes = [
        f"Pooled over {scale.train_seeds} training seed(s) per point, {scale.eval_episodes} "
        f"held-out episodes each. Mean gain of the best design at equal data: {gain:+.3f}; "
        f"data sizes where the two intervals separate: {apart or 'none'}.",
        f"The human design's {sizes[-1]}-demonstration success ({human[-1]:.3f}), first reached "
        f"at {plateau or float('nan'):.0f} demonstrations on its own curve, is reached by the best "
        f"design at {needed or float('nan'):.0f}: {ratio or float('nan'):.1f}× less data than "
        f"{sizes[-1]}, {ratio_at_plateau or float('nan'):.1f}× less than the human's first.",
    ]
    X.write_result(
        NAME,
        scale,
        rows,
        ["design", "deltas [cm]", "demonstrations", "π^T success", "95 % CI", "goal occluded"],
        notes=notes,
        separated_at=apart,
        train_seeds=scale.train_seeds,
        mean_gain_at_equal_data=gain,
        best_design_data_for_human_max=needed,
        data_ratio=ratio,
        human_data_for_human_max=plateau,
        data_ratio_at_plateau=ratio_at_plateau,
        morph={k: d.to_dict() for k, d in designs.items()},
    )
    print(f"mean gain at equal data: {gain:+.3f}; data ratio for the human's best success: {ratio}")

    fig = Figure(figsize=(5.5, 3.8))
    ax = fig.add_subplot()
    for name, curve in curves.items():
        rate = np.array([r["success"] for r in curve])
        ci = np.array([r["ci95"] for r in curve])
        ax.plot(sizes, rate, "o-", label=f"{name} design")
        ax.fill_between(sizes, ci[:, 0], ci[:, 1], alpha=0.2)
    ax.set_xscale("log")
    ax.set_xticks(sizes, [str(n) for n in sizes])
    ax.minorticks_off()
    ax.set_xlabel("demonstrations on the design (log scale)")
    ax.set_ylabel(f"π^T reach success ({X.episodes_label(scale)})")
    top = max(hi for curve in curves.values() for _, hi in (r["ci95"] for r in curve))
    ax.set_ylim(0, min(1.05, max(0.25, 1.2 * top)))  # the curves, not the empty top of the axis
    ax.set_title(f"B. data efficiency, scale {scale.name!r}: mean gain {gain:+.1%}")
    ax.legend()
    X.save_figure(NAME, scale, fig)


if __name__ == "__main__":
    main()
