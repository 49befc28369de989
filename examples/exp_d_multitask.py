"""Experiment D — multi-task regularisation: the design optimised on reach alone against the one
optimised on the three manipulation tasks (pick, place, close).

One PRISM policy is trained on all four tasks' demonstrations across random designs; its π_R scores
designs in two searches, one on reach and one on the mean of pick, place and close. The figure draws
both designs' link lengths beside the human design's, and each design's π_R success per task. The
paper: including the manipulation tasks regularises the design towards shorter, more
manageable links than the reach-only optimum.
The table also gives each design's occlusion rate per task (`magic inspect`): the share of the task's
target that the design's own body hides from its head camera.

    python examples/exp_d_multitask.py --scale small    # docs/results/d_multitask.*
"""

from __future__ import annotations

from matplotlib.figure import Figure

from morphgym import LINKS, TASKS, Morphology
from optimize import experiments as X

NAME = "d_multitask"


def main() -> None:
    scale = X.parse_args(__doc__)

    from optimize.run import run

    cfg = scale.base.updated(
        out=scale.root / "multitask",
        collect={"tasks": TASKS, "episodes": scale.multitask_episodes},
        train={"steps": scale.multitask_steps},
    )
    run(cfg, stages=("collect", "train"))
    policy = cfg.out / "policy"
    searches = {
        group: X.search_designs(
            scale,
            policy,
            cfg.out / f"search_{group}",
            group,
            "onboard",
            scale.multitask_budget,
            scale.multitask_search_episodes,
        )
        for group in ("reach", "manipulation")
    }
    designs = {
        "human": Morphology.human(),
        "reach-optimised": X.best_design(searches["reach"]),
        "manipulation-optimised": X.best_design(searches["manipulation"]),
    }
    rows = []
    for name, design in designs.items():
        row = {"design": name, "deltas [cm]": X.fmt_design(design)}
        row |= {
            f"{link} [cm]": f"{v:.1f}" for link, v in zip(LINKS, X.lengths_cm(design), strict=True)
        }
        for task in TASKS:
            row[task] = X.success(scale, policy, design, task=task)["success"]
        row["manipulation mean"] = sum(row[t] for t in TASKS[1:]) / 3
        for task in TASKS:  # the same network's privileged branch: what the kinematics allow
            row[f"{task} π_P"] = X.success(scale, policy, design, task=task, mode="privileged")[
                "success"
            ]
        hidden = X.occlusion(scale, design)
        row |= {f"{task} occluded": hidden[task] for task in TASKS}
        row["morph"] = design.to_dict()
        rows.append(row)
    X.write_result(
        NAME,
        scale,
        rows,
        [
            "design",
            *(f"{link} [cm]" for link in LINKS),
            *TASKS,
            "manipulation mean",
            *(f"{t} π_P" for t in TASKS),
            *(f"{t} occluded" for t in TASKS),
        ],
    )

    fig = Figure(figsize=(15, 3.8))
    left, middle, right = fig.subplots(1, 3, gridspec_kw={"width_ratios": [7, 4, 4]})
    X.grouped_bars(
        left, list(LINKS), {r["design"]: X.lengths_cm(designs[r["design"]]) for r in rows}
    )
    left.set_ylabel("link length [cm]")
    left.set_title("link lengths")
    for ax, suffix, label in ((middle, "", "onboard π_R"), (right, " π_P", "privileged π_P")):
        X.grouped_bars(ax, list(TASKS), {r["design"]: [r[t + suffix] for t in TASKS] for r in rows})
        ax.set_ylabel(f"success ({scale.eval_episodes} episodes)")
        ax.set_ylim(0, 1.05)
        ax.set_title(f"{label} success per task")
    fig.suptitle(f"D. reach-only vs manipulation-optimised design, scale {scale.name!r}")
    X.save_figure(NAME, scale, fig)


if __name__ == "__main__":
    main()
