"""Experiment C — privileged vs onboard objective: what happens when the search scores designs with π_P.

The same PRISM policy gives both surrogates: π_R (onboard camera) and π_P (privileged state). A
search with each names a design; both designs are then scored with both policies, one policy per
training seed (``--train-seeds``, pooled with Wilson intervals). The paper: the π_P-optimised design
drops by 84 % when the robot has to work from its camera (π_R), while the π_R-optimised design does
well in both settings.

Both searches score a design by the *timed* success rate (``magic optimize --score timed``): the
success rate averaged over every step budget from 1 to the episode's 200 steps, so a success at step
t counts (201 − t) / 200. With the ground truth π_P reaches the goal on nearly every design, and the
paper's success rate then ties them all (the human design, trial 0, wins every tie); the timed rate
still orders them by how soon they succeed. It is the paper's objective, the success rate of the
policy on the task, averaged over horizons instead of taken at one, and the same for both branches.
The table's last column is the share of the reach goal marker that each design's own body hides from
its head camera (`magic inspect`'s occlusion rate).

    python examples/exp_c_privileged_objective.py --scale small   # docs/results/c_privileged_objective.*
"""

from __future__ import annotations

from morphgym import Morphology
from optimize import experiments as X

NAME = "c_privileged_objective"
SCORE = "timed"  # the searches' score (module docstring)


def main() -> None:
    scale = X.parse_args(__doc__)

    base = X.base_run(scale)
    policies = X.seed_policies(scale, scale.base)
    budget, episodes = scale.timed_search_budget, scale.base.search.episodes
    folders = {
        "π_R-optimised": ("search_timed", "onboard"),
        "π_P-optimised": ("search_privileged_timed", "privileged"),
    }
    searches = {
        name: X.search_designs(
            scale, policies[0], base / folder, "reach", objective, budget, episodes, score=SCORE
        )
        for name, (folder, objective) in folders.items()
    }
    histories = {name: X.search_history(base / folder) for name, (folder, _) in folders.items()}
    designs = {name: X.best_design(best) for name, best in searches.items()}
    designs["human"] = Morphology.human()
    rows, scores = [], {}
    for name, design in designs.items():
        onboard = X.pooled_success(scale, policies, design, mode="onboard")
        privileged = X.pooled_success(scale, policies, design, mode="privileged")
        scores[name] = {"onboard": onboard, "privileged": privileged}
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
                "π_P timed": privileged["timed"],
                "π_R success": onboard["success"],
                "π_R 95 % CI": onboard["ci95"],
                "π_R timed": onboard["timed"],
                "π_R per seed": onboard["per_seed"],
                "relative drop π_P → π_R": drop,
                "goal occluded": X.occlusion(scale, design)["reach"],
                "morph": design.to_dict(),
            }
        )
    pr, pp = scores["π_R-optimised"]["onboard"], scores["π_P-optimised"]["onboard"]
    separate = X.separated(pr, pp)
    notes = [
        f"Pooled over {scale.train_seeds} training seed(s), {scale.eval_episodes} held-out "
        f"episodes each. π_R on the π_R- against the π_P-optimised design: "
        f"{pr['success']:.3f} against {pp['success']:.3f}, intervals "
        + ("apart: a finding." if separate else "overlap: within the noise."),
        *(X.history_line(f"{name} search", h) for name, h in histories.items()),
    ]
    X.write_result(
        NAME,
        scale,
        rows,
        [
            "design",
            "deltas [cm]",
            "π_P success",
            "π_P 95 % CI",
            "π_P timed",
            "π_R success",
            "π_R 95 % CI",
            "π_R timed",
            "relative drop π_P → π_R",
            "goal occluded",
        ],
        notes=notes,
        score=SCORE,
        train_seeds=scale.train_seeds,
        onboard_separated=separate,
        searches=histories,
        top_k={name: best["top_k"] for name, best in searches.items()},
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
    X.history_figure(NAME, scale, histories)


if __name__ == "__main__":
    main()
