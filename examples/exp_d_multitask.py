"""Experiment D — multi-task regularisation: the design optimised on reach alone against the one
optimised on the three manipulation tasks (pick, place, close).

One PRISM policy is trained on all four tasks' demonstrations across random designs; its π_R scores
designs in two searches, one on reach and one on the mean of pick, place and close. The figure draws
both designs' link lengths beside the human design's, and each design's π_R success per task. The
paper: including the manipulation tasks regularises the design towards shorter, more
manageable links than the reach-only optimum.
The table also gives each design's occlusion rate per task (`magic inspect`): the share of the task's
target that the design's own body hides from its head camera. The multi-task policy is trained with
``--train-seeds`` seeds on the same demonstrations; the first is the searches' surrogate, and every
rate pools them all (Wilson intervals). Below the table, the link lengths of each search's top 3
designs (re-evaluated), so that "shorter links" is read from more than one design.

    python examples/exp_d_multitask.py --scale small    # docs/results/d_multitask.*
"""

from __future__ import annotations

from matplotlib.figure import Figure

from morphgym import LINKS, TASKS, Morphology
from optimize import experiments as X

NAME = "d_multitask"


def main() -> None:
    scale = X.parse_args(__doc__)

    from optimize.app.pipeline import run

    cfg = scale.base.updated(
        out=scale.root / "multitask",
        tasks=TASKS,
        collect={"episodes": scale.multitask_episodes},
        train={"steps": scale.multitask_train_steps},
    )
    run(cfg, stages=("collect", "train"))
    policies = X.seed_policies(scale, cfg)
    searches = {
        group: X.search_designs(
            scale,
            policies[0],
            cfg.out / f"search_{group}",
            group,
            "onboard",
            scale.multitask_search_budget,
            scale.multitask_search_episodes,
            top_k=3,
            pruner="none",  # a few episodes a task already
        )
        for group in ("reach", "manipulation")
    }
    histories = {g: X.search_history(cfg.out / f"search_{g}") for g in searches}
    designs = {
        "human": Morphology.human(),
        "reach-optimised": X.best_design(searches["reach"]),
        "manipulation-optimised": X.best_design(searches["manipulation"]),
    }
    rows, manipulation = [], {}
    for name, design in designs.items():
        row = {"design": name, "deltas [cm]": X.fmt_design(design)}
        row |= {
            f"{link} [cm]": f"{v:.1f}" for link, v in zip(LINKS, X.lengths_cm(design), strict=True)
        }
        rates = {task: X.pooled_success(scale, policies, design, task=task) for task in TASKS}
        for task in TASKS:
            row[task] = rates[task]["success"]
        manipulation[name] = X.pool([rates[t] for t in TASKS[1:]])
        row["manipulation mean"] = manipulation[name]["success"]
        row["manipulation 95 % CI"] = manipulation[name]["ci95"]
        per_seed = zip(*(rates[t]["per_seed"] for t in TASKS[1:]), strict=True)
        row["manipulation per seed"] = [sum(s) / len(s) for s in per_seed]  # equal episodes
        for task in TASKS:  # the same network's privileged branch: what the kinematics allow
            row[f"{task} π_P"] = X.pooled_success(
                scale, policies, design, task=task, mode="privileged"
            )["success"]
        hidden = X.occlusion(scale, design)
        row |= {f"{task} occluded": hidden[task] for task in TASKS}
        row["morph"] = design.to_dict()
        rows.append(row)
    optimised, human = manipulation["manipulation-optimised"], manipulation["human"]
    top, top_lines = X.top_designs(searches)
    notes = [
        f"Pooled over {scale.train_seeds} training seed(s), {scale.eval_episodes} held-out "
        "episodes per task and seed. Manipulation (pick, place, close pooled): "
        f"manipulation-optimised {optimised['success']:.3f} against human {human['success']:.3f}, "
        "intervals "
        + ("apart: a finding." if X.separated(optimised, human) else "overlap: within the noise."),
        *(X.history_line(f"the {g} search", h) for g, h in histories.items()),
        "",
        *top_lines,
    ]
    X.write_result(
        NAME,
        scale,
        rows,
        [
            "design",
            *(f"{link} [cm]" for link in LINKS),
            *TASKS,
            "manipulation mean",
            "manipulation 95 % CI",
            *(f"{t} π_P" for t in TASKS),
            *(f"{t} occluded" for t in TASKS),
        ],
        notes=notes,
        train_seeds=scale.train_seeds,
        manipulation_separated=X.separated(optimised, human),
        top_designs=top,
        searches=histories,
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
        ax.set_ylabel(f"success ({X.episodes_label(scale)})")
        ax.set_ylim(0, 1.05)
        ax.get_legend().remove()  # the link panel's legend names the same colours
        ax.set_title(f"{label} success per task")
    fig.suptitle(f"D. reach-only vs manipulation-optimised design, scale {scale.name!r}")
    X.save_figure(NAME, scale, fig)
    X.history_figure(NAME, scale, histories)


if __name__ == "__main__":
    main()
