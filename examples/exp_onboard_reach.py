"""What makes π_R see: the onboard policy on reach, collected, trained and evaluated from scratch.

Reach demonstrations on random designs (Algorithm 1) → PRISM → π_R scored on held-out episodes (seeds
from ``--eval-seed``, 10⁶ by default) of the human design and of 8 fixed random designs, beside π_P
on the human design. Every stage resumes what is on disk (``--runs``).

Without ``--ablation`` or ``--arms`` it trains row 0 (``paper``) and the project's default
configuration (``DEFAULT_ARMS[scale]``: perturbed frames and the target rotation, with three
times the steps at ``small``). With it, every
arm of ``ARMS``: row 0 is the paper's PRISM, each other arm changes one thing (docs/notebook/onboard-reach.md,
"What makes π_R see"). ``--seeds 0 1`` adds training seeds.

Time here (2 cores, measured 2026-12-16): ``quick`` ≈ 8 min an arm (collection 1.5 min, once;
perturbation 0.7 min, training 3 min, evaluation ~4 min: failing episodes run their 200 steps), so
≈ 17 min for the default two; ``small`` ≈ 50 min for the default two (collection 6 min,
perturbation 2.7 min, training 6 min for row 0 and 16 min for the default arm's 30 000 steps,
evaluation ~6–10 min an arm). ``--ablation`` multiplies the training and evaluation by the arms
(``dagger-4`` adds ~8 min of rounds); ``--designs 0`` scores the human design only (~1 min an arm).

    python examples/exp_onboard_reach.py --scale quick
    python examples/exp_onboard_reach.py --scale small --ablation --seeds 0 1

Writes docs/results/onboard_reach.{md,json,png} (under ``--runs`` when given). Its last line is
``onboard reach: human H random R privileged P`` for the first seed of the scale's default arm
when it ran, else of the first arm.

The scales are values of ``optimize.experiments.Scale`` (its module docstring says how): an arm
trains on the preset's ``collect.episodes`` reach demonstrations for ``train.steps`` (times its
``steps_factor``), and π_R is scored on ``eval_episodes`` a design of the human design and of
``extra_designs`` random ones.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import time
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
import tyro
from matplotlib.figure import Figure

from morphgym import Morphology, side_by_side
from morphgym.collect import CollectConfig, collect
from morphgym.dataset import read_shard_attrs, shard_paths
from morphgym.perturb import PerturbConfig, perturb
from optimize import experiments as X
from optimize.app.dagger import DaggerConfig
from optimize.evaluate import EvalResult
from prism import ChunkFollower, PrismDataset, load_policy

NAME = "onboard_reach"

#: small's 64 evaluation episodes a design, on 8 random designs beside the human one
_SMALL = dataclasses.replace(X.SCALES["small"], extra_designs=8)
SCALES: dict[str, X.Scale] = {
    "tiny": dataclasses.replace(X.SCALES["tiny"], eval_episodes=2).resized(
        collect={"episodes": 8}, train={"steps": 20}
    ),
    "quick": dataclasses.replace(_SMALL, name="quick"),  # the quick preset's 1000 and 4000
    "small": _SMALL.resized(train={"steps": 10_000}),  # the preset's 30 000 is the -3x arm's
}

#: The arms of the ablation: PRISMConfig fields over the paper's configuration (row 0). Nested
#: fields are dicts (``model``). Each arm beyond the paper is named in docs/prism.md.
ARMS: dict[str, dict[str, Any]] = {
    "paper": {},
    "align-sum": {"align_reduction": "sum", "stop_gradient": "privileged"},
    "state-ee": {"model": {"state_head": ("ee",)}, "weight_state": 1.0},
    "coord-state": {"model": {"state_head": ("ee",), "coord_channels": True}, "weight_state": 1.0},
    "no-augment": {"augment": {"prob": 0.0}},
    "image-goal": {"model": {"onboard_goal": False}},
    "hold-weight": {"hold_weight": 0.3},
    "dagger-4": {
        "dagger": {"rounds": 4, "episodes": 200, "beta": 0.3, "max_steps": 80, "steps": 2000}
    },
    "dart": {"collect": {"noise_xyz": 0.005, "noise_rot": 0.03, "kick_prob": 0.05}},
    "slerp": {"collect": {"rotation_schedule": "slerp"}},
    "paper-long": {"steps": 12000},
    "perturb-32": {"perturb": {"frames": 32, "joints": 0.2}},
    "perturb-32-long": {"perturb": {"frames": 32, "joints": 0.2}, "steps": 12000},
    "target-rot": {"rotation_action": "target"},
    "perturb-32-target": {"perturb": {"frames": 32, "joints": 0.2}, "rotation_action": "target"},
    # Three times the scale's steps (the perturbed frames double the data).
    "perturb-32-target-3x": {
        "perturb": {"frames": 32, "joints": 0.2},
        "steps_factor": 3,
        "rotation_action": "target",
    },
    # Beside the far frames, 32 within a few centimetres of the demonstration: the hold's corrections.
    "perturb-32-near-target": {
        "perturb": [{"frames": 32, "joints": 0.2}, {"frames": 32, "joints": 0.05}],
        "rotation_action": "target",
    },
    "perturb-32-long-target": {
        "perturb": {"frames": 32, "joints": 0.2},
        "steps": 12000,
        "rotation_action": "target",
    },
}
#: What the project runs by default (``magic run --config quick``); without ``--arms`` the script
#: trains the scale's default arm (this one, or with 3× the steps at ``small``) beside row 0.
DEFAULT_ARM = "perturb-32-target"
#: The arm that is the project's default configuration at each scale (measured best): at small,
#: 30 000 steps made 0.64 against 0.50 at 10 000.
DEFAULT_ARMS = {"tiny": DEFAULT_ARM, "quick": DEFAULT_ARM, "small": "perturb-32-target-3x"}


@dataclasses.dataclass(frozen=True)
class Args(X.OnboardArgs):
    """What makes π_R see: collect, train and evaluate π_R on reach from scratch."""

    scale: Annotated[
        Literal["tiny", "quick", "small"],
        tyro.conf.arg(
            help="tiny (the tests, ~2 min), quick (~17 min) or small (~50 min) for the default "
            "two arms on a 2-core CPU, ~8 / ~25 min an arm; the module docstring has the parts"
        ),
    ] = "quick"
    ablation: Annotated[bool, tyro.conf.arg(help="train and score every arm of ARMS")] = False
    arms: Annotated[
        tuple[str, ...], tyro.conf.arg(help="arms to run (default: all with --ablation)")
    ] = ()
    runs: Annotated[Path | None, tyro.conf.arg(help="run folder (default runs/onboard_reach)")] = (
        None
    )
    designs: Annotated[
        int | None, tyro.conf.arg(help="random designs scored (default: the scale's)")
    ] = None
    name: Annotated[str, tyro.conf.arg(help="file stem of the results")] = NAME
    image_size: Annotated[
        int | None, tyro.conf.arg(help="onboard image side [px] (default: the scale's)")
    ] = None

    def __post_init__(self) -> None:
        unknown = [a for a in self.arms if a not in ARMS]
        if unknown:
            raise SystemExit(f"exp_onboard_reach: unknown arms {unknown}; valid: {list(ARMS)}")


def arm_data(arm: str, root: Path, scale: X.Scale) -> tuple[Path, float]:
    """The arm's dataset folder, collected (or resumed) with its ``collect`` fields; its wall [s]."""
    fields = ARMS[arm].get("collect", {})
    name = "data" + "".join(f"-{k}{v}" for k, v in sorted(fields.items()))
    cfg = CollectConfig(
        task="reach",
        episodes=scale.preset.collect.episodes,
        morph="random",
        workers=scale.workers,
        out=root / name,
        image_size=scale.image_size,
        **fields,
    )
    collect(cfg)
    # The wall of the whole collection (this call may only have resumed it): the units' own wall
    # times shared among the workers.
    units = [read_shard_attrs(p) for p in shard_paths(cfg.out)]
    return cfg.out, sum(u["wall_s"] for u in units) / scale.workers


def perturbed_data(arm: str, data: Path, workers: int) -> tuple[list[Path], float]:
    """The arm's expert-labelled states near the demonstrations of ``data`` (``perturb`` fields,
    ``magic perturb``; a list of them makes one folder each), made or resumed; the folders and their
    wall [s] shared among the workers."""
    spec = ARMS[arm]["perturb"]
    folders, wall = [], 0.0
    for fields in spec if isinstance(spec, list) else [spec]:
        name = data.name + "".join(f"-perturb{k}{v}" for k, v in sorted(fields.items()))
        out = data.parent / name
        summary = perturb(PerturbConfig(data=data, out=out, workers=workers, **fields))
        folders.append(out)
        wall += summary["wall_s"] / workers
    return folders, wall


def scored(run: Path, design: Morphology, mode: str, scale: X.Scale) -> dict[str, Any]:
    """``evaluate`` of ``run`` on ``design`` (reach) in ``mode`` on the scale's held-out episodes,
    kept in ``run/evals/`` for the checkpoint it scored."""
    key = (
        "human"
        if design == Morphology.human()
        else "_".join(f"{v:+.4f}" for v in design.to_array())
    )
    config = scale.eval_config(mode)
    return X.cached_evaluation(run, design, "reach", config, key, EvalResult.to_dict)


def pooled(results: list[dict[str, Any]]) -> dict[str, Any]:
    """Success, Wilson interval and median final / smallest errors over several evaluations."""
    rates = [{"success": r["success_rate"], "episodes": len(r["successes"])} for r in results]
    final = [f for r in results for f in r["final"]]
    smallest = [f for r in results for f in r["smallest"]]

    def median(rows: list[dict[str, float]], key: str, scale: float) -> float | None:
        values = [row[key] for row in rows if key in row]
        return float(np.median(values)) * scale if values else None

    return X.pool(rates, per_row=False) | {
        "final_distance_mm": median(final, "goal_distance", 1000.0),
        "final_angle_deg": median(final, "goal_angle", 180.0 / np.pi),
        "smallest_distance_mm": median(smallest, "goal_distance", 1000.0),
        "smallest_angle_deg": median(smallest, "goal_angle", 180.0 / np.pi),
    }


def main(args: Args) -> dict[str, Any]:
    scale = X.chosen_scale(SCALES[args.scale], args.eval_seed, args.workers, args.image_size)
    if args.designs is not None:
        scale = dataclasses.replace(scale, extra_designs=args.designs)
    native = scale.image_size == SCALES[args.scale].image_size  # else another run folder
    folder = args.scale if native else f"{args.scale}-{scale.image_size}px"
    root, results = X.run_folders(args.runs, NAME, folder)
    default = DEFAULT_ARMS[args.scale]
    arms = list(args.arms) or (list(ARMS) if args.ablation else ["paper", default])
    t0 = time.perf_counter()
    designs = [Morphology.human(), *X.random_designs(scale.extra_designs)]
    demonstrations = scale.preset.collect.episodes
    rows, datasets = [], {}
    for arm in arms:
        data, collect_s = arm_data(arm, root, scale)
        sources = [data]
        if "perturb" in ARMS[arm]:
            extra, perturb_s = perturbed_data(arm, data, scale.workers)
            sources, collect_s = [data, *extra], collect_s + perturb_s
        if tuple(sources) not in datasets:
            datasets[tuple(sources)] = PrismDataset(sources, cache_images=demonstrations <= 2000)
        for seed in args.seeds:
            cfg = X.arm_config(ARMS[arm], scale, seed, root / f"{arm}-s{seed}")
            train_s = X.train_or_resume(
                cfg, functools.partial(datasets.get, tuple(sources)), "onboard reach"
            )
            policy = cfg.out
            if "dagger" in ARMS[arm]:  # the arm's rounds from its run
                rounds = DaggerConfig(
                    policy=cfg.out,
                    data=(data,),
                    out=cfg.out / "dagger",
                    workers=scale.workers,
                    **ARMS[arm]["dagger"],
                )
                policy, dagger_s = X.dagger_rounds(rounds)
                train_s += dagger_s
            t_eval = time.perf_counter()
            human = scored(policy, designs[0], "onboard", scale)
            privileged = scored(policy, designs[0], "privileged", scale)
            others = [scored(policy, d, "onboard", scale) for d in designs[1:]]
            records = [json.loads(x) for x in (policy / "metrics.jsonl").read_text().splitlines()]
            last = [r for r in records if "align_distance" in r][-1:]
            row = {
                "arm": arm,
                "seed": seed,
                "config": ARMS[arm],
                "demonstrations": demonstrations,
                "steps": cfg.steps,
                "collect_min": collect_s / 60,
                "train_min": train_s / 60,
                "human": pooled([human]),
                "policy": str(policy),
                "human_seeds": human["seeds"],
                "human_successes": human["successes"],
                "random": pooled(others) if others else None,
                "random_per_design": [o["success_rate"] for o in others],
                "privileged_human": pooled([privileged]),
                "align_distance": last[0]["align_distance"] if last else None,
                "eval_min": (time.perf_counter() - t_eval) / 60,
            }
            rows.append(row)
            print(
                f"onboard reach: {arm} seed {seed}: human {row['human']['success']:.3f} "
                f"random {_rate(row['random'])} "
                f"privileged {row['privileged_human']['success']:.3f}",
                flush=True,
            )
    sizes = {"designs": scale.extra_designs, "default_arm": default}
    designed = [X.fmt_design(d) for d in designs]
    payload = X.result_payload(NAME, scale, sizes, rows, t0, designs=designed)
    write(results, payload, args.name)
    shown = default if default in arms else arms[0]
    first = next(r for r in rows if r["arm"] == shown)
    failed = [s for s, ok in zip(first["human_seeds"], first["human_successes"]) if not ok]
    if failed:  # the first failed held-out episode of the arm shown, as pictures
        episode_strip(
            Path(first["policy"]), failed[0], scale.image_size, results / f"{args.name}_episode.png"
        )
    print(
        f"onboard reach: human {first['human']['success']:.3f} "
        f"random {_rate(first['random'])} "
        f"privileged {first['privileged_human']['success']:.3f}"
    )
    return payload


def episode_strip(policy: Path, seed: int, image_size: int, path: Path, every: int = 10) -> None:
    """π_R on the human design from ``seed``: overview | onboard camera every ``every`` steps, six
    pairs in two rows (``path``, PNG): where the hand goes when the policy fails."""
    import gymnasium as gym
    import imageio.v2 as imageio

    policy_ = load_policy(policy)
    env = gym.make(
        "MorphReach-v0",
        morph=None,
        image_size=image_size,
        render_mode="rgb_array",
        rotation_action=policy_.rotation_action,
    )
    obs, _ = env.reset(seed=seed)
    follower = ChunkFollower(policy_, 1)  # as the evaluator acts (a chunked head's ensemble)
    pairs = []
    for step in range(6 * every):
        if step % every == 0:
            pairs.append(side_by_side(env.render(), obs["image"], fit="crop"))
        obs, _, terminated, truncated, _ = env.step(follower.act(obs, 0))
        if terminated or truncated:
            break
    env.close()
    while len(pairs) < 6:
        pairs.append(np.zeros_like(pairs[0]))
    rows = [np.concatenate(pairs[i : i + 3], axis=1) for i in (0, 3)]
    imageio.imwrite(path, np.concatenate(rows, axis=0)[::2, ::2])


def _rate(result: dict[str, Any] | None) -> str:
    return "–" if result is None else f"{result['success']:.3f}"


def _ci(result: dict[str, Any] | None) -> str:
    return "–" if result is None else f"{result['ci95'][0]:.2f}–{result['ci95'][1]:.2f}"


def _fmt(value: float | None, digits: int = 0) -> str:
    return "–" if value is None else f"{value:.{digits}f}"


def write(results: Path, payload: dict[str, Any], name: str = NAME) -> None:
    """``<name>.json`` (every number), ``.md`` (the table) and ``.png`` (the bars)."""
    scale = payload["scale"]
    lines = [
        f"Scale `{scale['name']}`: {scale['episodes']} reach demonstrations on random designs, "
        f"{scale['image_size']}² images, {scale['steps']} steps × {scale['batch_size']} (unless "
        "the row says otherwise); "
        f"{scale['eval_episodes']} held-out episodes (seeds from {payload['eval_seed']}) on the "
        + (
            f"human design and on each of {scale['designs']} random designs."
            if scale["designs"]
            else "human design (no random designs in this run)."
        ),
        "",
        "| arm | seed | steps | π_R human | 95 % CI | π_R random | 95 % CI | π_P human | final dist. "
        "[mm] | final angle [°] | smallest dist. [mm] | align dist. | collect [min] | "
        "train [min] |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in payload["rows"]:
        h, rnd = r["human"], r["random"]
        lines.append(
            f"| {r['arm']} | {r['seed']} | {r['steps']} | {_rate(h)} | {_ci(h)} | {_rate(rnd)} | {_ci(rnd)} "
            f"| {r['privileged_human']['success']:.3f} | {_fmt(h['final_distance_mm'])} "
            f"| {_fmt(h['final_angle_deg'], 1)} | {_fmt(h['smallest_distance_mm'])} "
            f"| {_fmt(r['align_distance'], 2)} | {r['collect_min']:.1f} | {r['train_min']:.1f} |"
        )
    X.write_table(results, name, payload, lines)
    fig = Figure(figsize=(max(5.0, 1.2 * len(payload["rows"])), 3.4))
    ax = fig.subplots()
    labels = [f"{r['arm']}\ns{r['seed']}" for r in payload["rows"]]
    x = np.arange(len(labels))
    for offset, key, label in ((-0.2, "human", "human design"), (0.2, "random", "random designs")):
        empty = {"success": np.nan, "ci95": [np.nan, np.nan]}
        values = np.array([(r[key] or empty)["success"] for r in payload["rows"]])
        ci = np.array([(r[key] or empty)["ci95"] for r in payload["rows"]]).reshape(-1, 2)
        err = np.vstack([values - ci[:, 0], ci[:, 1] - values]).clip(min=0)
        ax.bar(x + offset, values, 0.4, yerr=err, capsize=3, label=f"π_R, {label}")
    ax.set_xticks(x, labels)
    ax.set_ylim(0, 1)
    ax.set_ylabel("reach success (95 % Wilson CI)")
    ax.legend(fontsize=8)
    fig.savefig(results / f"{name}.png", dpi=110, bbox_inches="tight")


if __name__ == "__main__":
    main(tyro.cli(Args))
