"""Experiment C — privileged vs onboard objective: what happens when the search scores designs with π_P.

The same PRISM policy gives both surrogates: π_R (onboard camera) and π_P (privileged state). A
search with each names a design; both designs are then scored with both policies. The paper: the
π_P-optimised design drops by 84 % when the robot has to work from its camera (π_R), while the
π_R-optimised design does well in both settings. The table's last column is the share of the reach
goal marker that each design's own body hides from its head camera (`magic inspect`'s occlusion rate).

    python examples/exp_c_privileged_objective.py --scale small   # docs/results/c_privileged_objective.*
"""

from __future__ import annotations

from morphgym import Morphology
from optimize import experiments as X

NAME = "c_privileged_objective"


def main() -> None:
    scale = X.parse_args(__doc__)

    base = X.base_run(scale)
    policy = base / "policy"
    budget, episodes = scale.base.search.budget, scale.base.search.episodes
    searches = {
        "π_R-optimised": X.search_designs(
            scale, policy, base / "search", "reach", "onboard", budget, episodes
        ),
        "π_P-optimised": X.search_designs(
            scale,
            policy,
            base / "search_privileged",
            "reach",
            "privileged",
            budget,
            episodes,
        ),
    }
    designs = {name: X.best_design(best) for name, best in searches.items()}
    designs["human"] = Morphology.human()
    rows = []
    for name, design in designs.items():
        onboard = X.success(scale, policy, design, mode="onboard")
        privileged = X.success(scale, policy, design, mode="privileged")
        drop = (
            (privileged["success"] - onboard["success"]) / privileged["success"]
            if privileged["success"] > 0
            else None
        )
        rows.append(
            {
                "design": name,
                "deltas [cm]": X.fmt_design(design),
                "π_P success": privileged["success"],
                "π_P 95 % CI": privileged["ci95"],
                "π_R success": onboard["success"],
                "π_R 95 % CI": onboard["ci95"],
                "relative drop π_P → π_R": drop,
                "goal occluded": X.occlusion(scale, design)["reach"],
                "morph": design.to_dict(),
            }
        )
    X.write_result(
        NAME,
        scale,
        rows,
        [
            "design",
            "deltas [cm]",
            "π_P success",
            "π_P 95 % CI",
            "π_R success",
            "π_R 95 % CI",
            "relative drop π_P → π_R",
            "goal occluded",
        ],
    )

    X.design_bars(
        NAME,
        scale,
        rows,
        {
            "privileged (π_P)": ("π_P success", "π_P 95 % CI"),
            "onboard (π_R)": ("π_R success", "π_R 95 % CI"),
        },
        f"C. privileged vs onboard objective, scale {scale.name!r}",
        width=6,
    )


if __name__ == "__main__":
    main()
