"""Experiment E — the camera is part of the design (beyond the paper): links, camera mount, or both.

The paper's Future Work names it: "include sensor placement during the optimization". Here the
onboard camera's mount on the head (``camera_forward``, ``camera_height``, ``camera_pitch``,
docs/robot.md) joins the seven link deltas. Two policies, each on reach demonstrations across
random designs, one per training seed (``--train-seeds``):

- **mounts**: PRISM trained on data whose designs draw the links *and* the mount
  (``magic collect --camera-design``);
- **fixed** (the control): PRISM trained on the same number of demonstrations with today's mount.

The first seed of each is the surrogate of its searches: the mounts policy searches the links on
today's camera, the camera on the human links, and both (``magic optimize --design
links|camera|both``); the fixed policy can search the links alone (its morph observation has no
mount). Every best design, and the human design, is then scored on fresh held-out episodes by each
policy that can drive it (training seeds pooled, Wilson intervals), with the share of the reach goal
its own body hides from its camera (``magic inspect``'s occlusion rate) and what that camera sees.
The searches score the success rate (the paper's); the table adds the *timed* rate (experiment C's
score: the success rate averaged over every step budget from 1 to 200), which still orders designs
where success nears 1.

    python examples/exp_e_camera.py --scale small   # docs/results/e_camera.*
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from morphgym import Morphology
from optimize import experiments as X
from optimize.app.config import RunConfig

NAME = "e_camera"
SPACES = ("links", "camera", "both")  # the mounts policy's searches (optimize.design_space)
#: Training steps of E's policies where they differ from the scale's preset: 20 000 at ``small``
#: (two thirds of the base run's 30 000), so that two arms × two seeds train in under an hour here.
STEPS = {"small": 20_000}
WORKER_S = "(worker-s)"  # a stage's seconds summed over its workers, not its wall
ARM_LABELS = {"mounts": "π_R across mounts", "fixed": "π_R on today's mount"}


def arms(scale: X.Scale) -> dict[str, RunConfig]:
    """The two policies' runs: reach demonstrations across random designs (with random mounts
    for ``mounts``), perturbed frames and PRISM, in ``<root>/e_camera/<arm>``."""
    root = scale.root / NAME
    train = {"steps": STEPS[scale.name]} if scale.name in STEPS else {}
    return {
        "mounts": scale.base.updated(
            out=root / "mounts", collect={"camera_design": True}, train=train
        ),
        "fixed": scale.base.updated(out=root / "fixed", train=train),
    }


class Walls:
    """The wall time [s] of each stage that did work, kept in ``<root>/e_camera/walls.json``
    across reruns (a resumed stage adds its time to the killed run's)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.walls: dict[str, float] = json.loads(path.read_text()) if path.exists() else {}

    def add(self, stage: str, seconds: float) -> None:
        """Adds ``seconds`` to the stage's wall."""
        self.set(stage, self.walls.get(stage, 0.0) + seconds)

    def set(self, stage: str, seconds: float) -> None:
        """The stage's wall, as another record (``summary.json``, ``metrics.jsonl``) has it."""
        self.walls[stage] = round(seconds, 1)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.path.write_text(json.dumps(self.walls, indent=1))


def train_arm(scale: X.Scale, arm: str, cfg: RunConfig, walls: Walls) -> list[Path]:
    """The arm's demonstrations, perturbed frames and one policy a training seed (resumed); their
    wall times as the collection's ``summary.json`` and each policy's ``metrics.jsonl`` record them
    (the last run of each, where it was resumed), and the perturbation's worker-seconds, which is
    what its ``perturb.json`` records (the sum over its shards: about ``workers`` × its wall)."""
    from optimize.app.pipeline import run

    run(cfg, stages=("collect", "train"))
    for task in cfg.tasks:
        summary = json.loads((cfg.data_folder(task) / "summary.json").read_text())
        walls.set(f"{arm}/collect/{task}", summary["wall_s"])
    for task in cfg.perturbed_tasks():
        summary = json.loads((cfg.perturbed_folder(task) / "perturb.json").read_text())
        walls.set(f"{arm}/perturb/{task} {WORKER_S}", summary["wall_s"])
    policies = X.seed_policies(scale, cfg)
    for policy in policies:
        records = (policy / "metrics.jsonl").read_text().splitlines()
        walls.set(f"{arm}/{policy.name}", max(json.loads(r).get("time_s", 0.0) for r in records))
    return policies


def searched(
    scale: X.Scale, arm: str, cfg: RunConfig, policy: Path, space: str, walls: Walls
) -> dict[str, Any]:
    """The arm's search over ``space`` with its first seed's policy (resumed; skipped when done)."""
    out = cfg.out / f"search_{space}"
    budget = scale.search_budget or cfg.search.budget
    finished = (out / "best.json").exists() and _complete(out / "best.json") >= budget
    t0 = time.perf_counter()
    best = X.search_designs(
        scale, policy, out, "reach", "onboard", budget, cfg.search.episodes, run=cfg, design=space
    )
    if not finished:
        walls.add(f"{arm}/search_{space}", time.perf_counter() - t0)
    return best


def _complete(best: Path) -> int:
    done = json.loads(best.read_text())
    return done["complete"] + (done.get("pruned") or 0)


def views(designs: dict[str, Morphology], side: int = 160) -> dict[str, tuple[Any, Any]]:
    """Each design's overview and onboard camera image at the reset of the first held-out
    evaluation episode (seed ``FRESH_SEED``), at ``side`` px for the figure."""
    import gymnasium as gym

    import morphgym

    out = {}
    for name, design in designs.items():
        with gym.make(
            morphgym.ENV_IDS["reach"],
            morph=design,
            image_size=side,
            camera_design=True,
            render_mode="rgb_array",
        ) as env:
            obs, _ = env.reset(seed=X.FRESH_SEED)
            out[name] = (env.render(), obs["image"])
    return out


def figure(scale: X.Scale, rows: list[dict[str, Any]], designs: dict[str, Morphology]) -> Path:
    """Bars of each policy's pooled success per design (95 % intervals; none where the policy
    cannot drive the design) above what each design's onboard camera sees."""
    from matplotlib.figure import Figure

    images = views(designs)
    n = len(rows)
    fig = Figure(figsize=(2.2 * n, 7.2))
    grid = fig.add_gridspec(2, n, height_ratios=(1.3, 1.0), hspace=0.45)
    ax = fig.add_subplot(grid[0, :])
    series = {label: f"{arm} success" for arm, label in ARM_LABELS.items()}
    X.grouped_bars(
        ax,
        [r["design"] for r in rows],
        {label: [_or_nan(r[col]) for r in rows] for label, col in series.items()},
        {
            label: [_or_nan(r[col.replace("success", "95 % CI")], 2) for r in rows]
            for label, col in series.items()
        },
    )  # no bar where the policy cannot drive the design
    ax.set_ylabel(f"reach success ({X.episodes_label(scale)})")
    ax.set_ylim(0, 1.05)
    ax.set_title(f"E. links, camera mount or both, scale {scale.name!r}")
    for i, row in enumerate(rows):
        sub = fig.add_subplot(grid[1, i])
        sub.imshow(np.asarray(images[row["design"]][1]))
        sub.set_title(row["design"] + "\n" + row["camera"].replace(", ", "\n"), fontsize=7)
        sub.axis("off")
    return X.save_figure(NAME, scale, fig)


def _or_nan(value: Any, width: int = 1) -> Any:
    """``value``, or NaN (``width`` of them) where it is None: no bar, no interval."""
    if value is not None:
        return value
    return float("nan") if width == 1 else (float("nan"),) * width


def main() -> None:
    scale = X.parse_args(__doc__)
    runs = arms(scale)
    walls = Walls(scale.root / NAME / "walls.json")
    policies = {arm: train_arm(scale, arm, cfg, walls) for arm, cfg in runs.items()}
    plan = [("mounts", s) for s in SPACES] + [("fixed", "links")]
    searches = {
        f"{arm}: {space}": searched(scale, arm, runs[arm], policies[arm][0], space, walls)
        for arm, space in plan
    }
    histories = {
        name: X.search_history(runs[name.split(":")[0]].out / f"search_{name.split(': ')[1]}")
        for name in searches
    }
    designs = {"human": Morphology.human()} | {
        name: X.best_design(best) for name, best in searches.items()
    }
    rows, scores = [], {}
    t0 = time.perf_counter()
    for name, design in designs.items():
        row: dict[str, Any] = {
            "design": name,
            "links [cm]": X.fmt_design(design),
            "camera": X.fmt_camera(design),
        }
        for arm in ARM_LABELS:  # the fixed policy has no mount in its observation
            drives = arm == "mounts" or design.default_camera
            score = X.pooled_success(scale, policies[arm], design) if drives else None
            scores[(name, arm)] = score
            row[f"{arm} success"] = None if score is None else score["success"]
            row[f"{arm} 95 % CI"] = None if score is None else score["ci95"]
            row[f"{arm} timed"] = None if score is None else score["timed"]
            row[f"{arm} per seed"] = None if score is None else score["per_seed"]
        row["goal occluded"] = X.occlusion(scale, design)["reach"]
        row["morph"] = design.design_dict()
        rows.append(row)
    walls.add("evaluations and occlusion", time.perf_counter() - t0)
    notes = findings(scale, scores, histories, walls.walls)
    columns = ["design", "links [cm]", "camera"]
    for arm in ARM_LABELS:
        columns += [f"{arm} success", f"{arm} 95 % CI", f"{arm} timed"]
    X.write_result(
        NAME,
        scale,
        rows,
        [*columns, "goal occluded"],
        notes=notes,
        train_steps={arm: cfg.train.steps for arm, cfg in runs.items()},
        train_seeds=scale.train_seeds,
        searches=histories,
        top_k={name: best["top_k"] for name, best in searches.items()},
        walls_s=walls.walls,
    )
    figure(scale, rows, designs)
    X.history_figure(NAME, scale, histories)


def findings(
    scale: X.Scale,
    scores: dict[tuple[str, str], dict[str, Any] | None],
    histories: dict[str, dict[str, Any]],
    walls: dict[str, float],
) -> list[str]:
    """The table's notes: each comparison the experiment asks, and whether its intervals are
    apart; the searches' histories; what it cost."""

    def versus(a: tuple[str, str], b: tuple[str, str]) -> str:
        x, y = scores[a], scores[b]
        assert x is not None and y is not None, (a, b)
        return (
            f"{a[1]} on '{a[0]}' {x['success']:.3f} [{x['ci95'][0]:.2f}, {x['ci95'][1]:.2f}] "
            f"against {b[1]} on '{b[0]}' {y['success']:.3f} [{y['ci95'][0]:.2f}, "
            f"{y['ci95'][1]:.2f}]: "
            + ("intervals apart." if X.separated(x, y) else "intervals overlap, within the noise.")
        )

    hours = sum(v for k, v in walls.items() if not k.endswith(WORKER_S)) / 3600
    perturbed = sum(v for k, v in walls.items() if k.endswith(WORKER_S)) / 60
    return [
        f"Pooled over {scale.train_seeds} training seed(s), {scale.eval_episodes} held-out "
        f"episodes each (seeds from {scale.eval_seed}). 'mounts': {ARM_LABELS['mounts']}, "
        f"'fixed': {ARM_LABELS['fixed']}; no score where the fixed policy would need a mount "
        "it has no input for.",
        "- Co-design against links alone: "
        + versus(("mounts: both", "mounts"), ("mounts: links", "mounts")),
        "- The camera alone against the human design: "
        + versus(("mounts: camera", "mounts"), ("human", "mounts")),
        "- What training across mounts costs on today's mount: "
        + versus(("human", "mounts"), ("human", "fixed"))
        + " On the mounts policy's links: "
        + versus(("mounts: links", "mounts"), ("mounts: links", "fixed")),
        "- The fixed policy's own links against the mounts policy's: "
        + versus(("fixed: links", "fixed"), ("mounts: links", "fixed")),
        *(X.history_line(f"{name} search", h) for name, h in histories.items()),
        f"Cost: {hours:.1f} h on this machine's 2 CPU cores, and the perturbed frames "
        f"{perturbed:.0f} worker-minutes; stage by stage in the json's walls_s.",
    ]


if __name__ == "__main__":
    main()
