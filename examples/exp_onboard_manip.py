"""π_R on the manipulation tasks: pick, place and close from the robot's own camera.

Experiment D's policy, at experiment D's scale: one PRISM network trained on the demonstrations of all
four tasks across random designs (Algorithm 1), then π_R and π_P scored on held-out episodes (seeds
from ``--eval-seed``, 10⁶ by default) of the human design, per task. Every stage resumes what is on
disk (``--runs``); the data are collected once and shared by the arms.

Row 0 (``paper``) is the paper's PRISM. The other arms carry the levers that made π_R work on reach
(docs/notebook/onboard-reach.md, "The rotation as a target orientation"): the target rotation, the perturbed
frames (``perturb-32-*``: reach only; ``perturb-all-*``: every task, the manipulation tasks' before
contact, morphgym.perturb) and more optimiser steps. ``--seeds 0 1`` adds training seeds.
``DEFAULT_ARM`` (``perturb-all-target-3x``) got π_R 0.16, 0.29 and 0.16 pooled over pick, place and
close on training seeds 0, 1 and 2 (docs/notebook/onboard-manipulation.md, "Perturbed frames on the
manipulation tasks").
``--insert-tol 0.03`` collects place with the expert's early release (π_P places; π_R lower).
An arm with ``ema_decay`` is scored twice, with its moving average and with its optimiser weights
(row ``<arm>@raw``, the same training); an arm with ``model.action_chunk`` > 1 three times: with
ACT's temporal ensemble, with each chunk's first action (``<arm>@first``) and with an ensemble
favouring the newer chunks (``<arm>@m-0.5``). The ``DERIVED`` arms continue another arm's run: a DAgger
round on pick, place and close (``*-dagger``), and the same fine-tuning on the expert data alone
(``*-finetune``, its control). ``--ensemble`` also scores each arm's training seeds acting as one
network (row ``<arm>+ensemble``: their actions averaged, ``prism.PolicyEnsemble``). An arm with
``snapshots`` keeps its weights at that many steps along the training
(``PRISMConfig.snapshot_every``) and chooses among them by π_R's success on validation episodes
(seeds from ``--select-seed``, 3·10⁶, apart from the test seeds): rows ``<arm>@best`` (the step
with the most validation wins over pick, place and close, for every task), ``<arm>@per-task``
(each task's own best step) and, with several seeds, ``<arm>@per-task-seeds`` (each task's best
among every seed's steps); the validation rates of every step are in the json and
``<name>_select.png``.

Time here (2 cores, measured 2026-12-17): ``small`` collects 4 × 300 demonstrations in ~8.5 min
(once; the perturbed frames ~0.5 min a task more), trains 6000 steps in ~7 min an arm (``*-3x``:
~30 min) and evaluates 4 tasks × 2 branches × 64 episodes in ~5 min an arm: ≈ 60 min for the
default two arms. ``tiny`` (the tests) takes about three minutes. ``medium`` (experiment D's at
that scale: 1000 demonstrations a task, 12 000 steps, 128 episodes a task; measured 2026-12-17)
collects in ~18 min with the perturbed frames, trains the default arm (36 000 steps) in ~60 min
and evaluates it in ~4 min; its dataset takes 12 GB of memory.

    python examples/exp_onboard_manip.py --scale small
    python examples/exp_onboard_manip.py --scale small --arms paper target-rot target-3x --seeds 0 1

Writes docs/results/onboard_manip.{md,json,png} (under ``--runs`` when given). Its last line is
``onboard manipulation: pick P place L close C mean M`` (π_R, human design) for the first seed of
``DEFAULT_ARM`` when it ran, else of the first arm.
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

from morphgym import TASKS, Morphology
from optimize import experiments as X
from optimize.app.dagger import DaggerConfig
from optimize.app.pipeline import StageTimer, collect_stage, perturb_stage_name
from optimize.evaluate import EvalConfig, EvalResult
from prism import PRISMConfig, PrismDataset, load_policy, snapshots, write_ensemble

NAME = "onboard_manip"
MANIPULATION = TASKS[1:]


def _experiment_d(scale: X.Scale) -> X.Scale:
    """``scale`` with experiment D's demonstrations a task and steps as its preset's."""
    return scale.resized(
        collect={"episodes": scale.multitask_episodes}, train={"steps": scale.multitask_steps}
    )


#: Values of ``optimize.experiments.Scale`` (its module docstring says how): an arm trains on the
#: preset's ``collect.episodes`` demonstrations a task for ``train.steps`` (times its
#: ``steps_factor``); π_R and π_P are scored on ``eval_episodes`` a task.
SCALES: dict[str, X.Scale] = {
    "tiny": _experiment_d(
        dataclasses.replace(X.SCALES["tiny"], eval_episodes=2, dagger_episodes=2)
    ),
    "small": _experiment_d(X.SCALES["small"]),
    "medium": _experiment_d(X.SCALES["medium"]),
}

#: Perturbed frames in every task's pre-contact phases with the target rotation, and with 3× the
#: steps the default arm (``DEFAULT_ARM``), whose fields most arms change in one.
_ALL: dict[str, Any] = {"rotation_action": "target", "perturb_frames": 32, "perturb_tasks": TASKS}
_DEFAULT = _ALL | {"steps_factor": 3}
#: The arms: row 0 is the paper's PRISM; ``rotation_action`` and ``steps_factor`` change the
#: training, ``perturb_frames`` adds perturbed frames to the ``perturb_tasks`` (reach unless named;
#: ``magic run --perturb-frames``).
ARMS: dict[str, dict[str, Any]] = {
    "paper": {},
    "target-rot": {"rotation_action": "target"},
    "perturb-32-target": {"rotation_action": "target", "perturb_frames": 32},
    "target-3x": {"rotation_action": "target", "steps_factor": 3},
    "perturb-32-target-3x": {"rotation_action": "target", "perturb_frames": 32, "steps_factor": 3},
    # perturbed frames in every task's pre-contact phases (morphgym.perturb.PHASES)
    "perturb-all-target": _ALL,
    "perturb-all-target-3x": _DEFAULT,
    # the same with the phase after the last drawn one allowed as a label (grasp, release, push)
    "perturb-next-target-3x": _ALL | {"perturb_labels": "next", "steps_factor": 3},
    # the default arm with encoder R keeping where things are: a spatial soft-argmax of 32
    # keypoints (Levine et al. 2016; not yet run on these tasks), or CoordConv's two
    # pixel-coordinate channels (docs/notebook/onboard-manipulation.md, "CoordConv channels")
    "perturb-all-target-3x-keypoint": _DEFAULT | {"model": {"image_encoder": "keypoint"}},
    "perturb-all-target-3x-coord": _DEFAULT | {"model": {"coord_channels": True}},
    # the default arm with the task in the convolutions (FiLM): against the task interference of
    # one small CNN serving four tasks (docs/notebook/onboard-manipulation.md, "More demonstrations")
    "perturb-all-target-3x-film": _DEFAULT | {"model": {"task_film": True}},
    # the default arm with action chunks (ACT, Zhao et al. 2023): the head predicts the next 8
    # actions, and each step executes the temporal ensemble of the last 8 chunks' predictions,
    # against the closed-loop drift of a one-frame π_R (and place's "just before / just after"
    # the release; docs/notebook/onboard-manipulation.md, "Action chunks")
    "perturb-all-target-3x-chunk8": _DEFAULT | {"model": {"action_chunk": 8}},
    # the default arm with DrQ's random shift of every training image (±4 px at 64²): against
    # encoder R's over-fitting to the demonstrations' images
    "perturb-all-target-3x-shift": _DEFAULT | {"augment": {"shift": 4}},
    # the default arm with proprioception: encoder R also reads the arm's joint angles (privileged
    # in the paper; a real robot's encoders measure them), so the camera must find the task, not
    # the hand. Beyond the paper; π_R collapsed on seed 0 (docs/notebook/onboard-manipulation.md)
    "perturb-all-target-3x-joints": _DEFAULT | {"model": {"onboard_state": ("joints",)}},
    # the default arm with a moving average of the weights (Polyak averaging, decay 0.999):
    # against the noise of the last steps' weights, the seeds' spread above. The run's own
    # optimiser weights are scored too (row "<arm>@raw"), the same training: a paired comparison
    "perturb-all-target-3x-ema": _DEFAULT | {"ema_decay": 0.999},
    # the default arm with Adam's rate falling along a half cosine to 0 over the 18 000 steps:
    # like the average, against the noise of the last steps, but by taking smaller ones
    "perturb-all-target-3x-cosine": _DEFAULT | {"lr_schedule": "cosine"},
    # the default arm with AdamW's decoupled weight decay 0.1, against over-fitting: encoder R
    # places the hand 2-3.5x worse on held-out episodes than on its training frames
    "perturb-all-target-3x-wd": _DEFAULT | {"weight_decay": 0.1},
    # the default arm with 3x the perturbed frames (96 per demonstration): on reach the encoder
    # lacked hand poses it had not seen more than steps (bench/pose_probe.py); the perturbed
    # folders of another count need another --runs
    "perturb96-all-target-3x": _DEFAULT | {"perturb_frames": 96},
    # the averaged arm trained straight for 24 000 steps: as long as the averaged arm and its
    # 6000-step continuation together, without the continuation's restart of Adam
    "perturb-all-target-4x-ema": _ALL | {"steps_factor": 4, "ema_decay": 0.999},
    # the coordinate channels with a moving average: the start of the -finetune arm below, which
    # combines the two levers that lie above the default arm's six networks
    # (docs/notebook/onboard-manipulation.md)
    "perturb-all-target-3x-coord-ema": (
        _DEFAULT | {"model": {"coord_channels": True}, "ema_decay": 0.999}
    ),
    # the default arm with its weights kept at six steps along the way (every 3000 at small):
    # the same training, so that its last step is the default arm's network. Each task's network
    # is then chosen among them by π_R's success on validation episodes (seeds from
    # --select-seed, never the test seeds): rows "<arm>@best" (one step for every task),
    # "<arm>@per-task" and, over the training seeds, "<arm>@per-task-seeds"
    "perturb-all-target-3x-select": _DEFAULT | {"snapshots": 6},
}
#: Arms that continue another arm's run (``start``, trained first when missing) on its data for
#: the scale's ``steps`` more (a third of the ``-3x`` arms'): one DAgger round on pick, place and
#: close (π_R drives, β = 0.3 expert steps, every visited state labelled by the expert, the
#: scale's ``dagger_episodes`` rollouts a task; optimize.app.dagger), and its control, the same
#: fine-tuning on the expert data alone, so that what DAgger adds is not the extra steps.
DERIVED: dict[str, dict[str, Any]] = {
    # labelled by the expert's plan as it runs when collecting: timeouts move it on, so a hand
    # π_R left far from the cube is told to close its fingers (22 % of pick's rollout frames
    # more than 5 cm from the cube, none of the demonstrations')
    "perturb-all-target-3x-ema-dagger": {
        "start": "perturb-all-target-3x-ema",
        "dagger": {"rounds": 1, "beta": 0.3, "max_steps": 150, "labels": "expert"},
    },
    # labelled by the patient expert: no timeouts; pick's plan follows the cube
    "perturb-all-target-3x-ema-dagger-patient": {
        "start": "perturb-all-target-3x-ema",
        "dagger": {"rounds": 1, "beta": 0.3, "max_steps": 150, "labels": "patient"},
    },
    "perturb-all-target-3x-ema-finetune": {"start": "perturb-all-target-3x-ema"},
    # the restart with the average on the coordinate channels' network
    # (docs/notebook/onboard-manipulation.md, "The coordinate channels with the average and the
    # restart": worse than either alone)
    "perturb-all-target-3x-coord-ema-finetune": {"start": "perturb-all-target-3x-coord-ema"},
}
for _name, _fields in DERIVED.items():  # the start's data and training fields, then its own
    ARMS[_name] = ARMS[_fields["start"]] | _fields
#: m of the temporal ensemble that a chunked arm is also scored with (weights exp(−m · i), i = 0
#: the oldest of the last k predictions): −0.5 weighs the newest 1, the one before 0.61, … 0.03.
CHUNK_M_NEWER = -0.5
#: First validation episode seed of the snapshot arms' choice: 2·10⁶ seeds DAgger's rollouts and
#: 10⁶ the test episodes, so 3·10⁶ is apart from both for any episode count below 10⁶.
SELECT_SEED = 3_000_000
#: The configuration the project runs (magic run's quick preset on these four tasks).
DEFAULT_ARM = "perturb-all-target-3x"


@dataclasses.dataclass(frozen=True)
class Args(X.OnboardArgs):
    """π_R on pick, place and close: collect, train and evaluate at experiment D's scale."""

    scale: Annotated[
        Literal["tiny", "small", "medium"],
        tyro.conf.arg(
            help="tiny (the tests, ~3 min), small (experiment D's, ~60 min) or medium "
            "(1000 demonstrations a task, 128 episodes; ~80 min for the default arm, 12 GB)"
        ),
    ] = "small"
    arms: Annotated[tuple[str, ...], tyro.conf.arg(help=f"arms to run, of {list(ARMS)}")] = (
        "paper",
        DEFAULT_ARM,
    )
    runs: Annotated[Path | None, tyro.conf.arg(help="run folder (default runs/onboard_manip)")] = (
        None
    )
    name: Annotated[str, tyro.conf.arg(help="file stem of the results")] = NAME
    insert_tol: Annotated[
        float | None,
        tyro.conf.arg(
            help="place expert's release distance [m] of the run's place data (default the "
            "expert's 0.012; 0.03 made the 3 cm rows of 2026-12-17: use another --runs)"
        ),
    ] = None
    ensemble: Annotated[
        bool,
        tyro.conf.arg(
            help="also score each arm's training seeds acting as one (their actions averaged, "
            "prism.PolicyEnsemble): row '<arm>+ensemble'"
        ),
    ] = False
    select_seed: Annotated[
        int,
        tyro.conf.arg(
            help="first validation episode seed, by which an arm with snapshots chooses its "
            "networks (kept apart from --eval-seed's test episodes)"
        ),
    ] = SELECT_SEED
    image_size: Annotated[
        int | None,
        tyro.conf.arg(
            help="onboard image side [px] of the data, training and evaluation (default the "
            "scale's: 64 at small); the data are collected at it, so use another --runs"
        ),
    ] = None

    def __post_init__(self) -> None:
        if self.image_size is not None and not 16 <= self.image_size <= 512:
            raise ValueError(
                f"exp_onboard_manip: --image-size {self.image_size} must lie in 16 … 512 px"
            )
        unknown = [a for a in self.arms if a not in ARMS]
        if unknown or not self.arms:
            raise ValueError(f"exp_onboard_manip: unknown arms {unknown}; valid: {list(ARMS)}")
        if abs(self.select_seed - self.eval_seed) < 10**6:
            raise ValueError(
                f"exp_onboard_manip: --select-seed {self.select_seed} lies within 10⁶ of "
                f"--eval-seed {self.eval_seed}; validation and test episodes must not overlap"
            )


def data_folders(
    arm: str, root: Path, scale: X.Scale, insert_tol: float | None = None
) -> tuple[list[Path], float]:
    """The four tasks' demonstrations (plus the arm's perturbed frames), collected at the scale's
    sizes or resumed in ``root/data``; and their wall [s] as the stages recorded it."""
    cfg = scale.preset.updated(
        out=root,
        tasks=TASKS,
        perturb_tasks=ARMS[arm].get("perturb_tasks", ("reach",)),
        collect={"insert_tol": insert_tol},
        perturb={
            "frames": ARMS[arm].get("perturb_frames", 0),
            "labels": ARMS[arm].get("perturb_labels", "nearest"),
        },
    )
    log: dict[str, Any] = {}
    folders = collect_stage(cfg, StageTimer(log))
    walls = root / "data" / "walls.json"  # the first call's walls: a resumed call skips stages
    saved = json.loads(walls.read_text()) if walls.exists() else {}
    saved |= {stage: row["wall_s"] for stage, row in log.items()}
    walls.write_text(json.dumps(saved, indent=1))
    stages = [f"collect/{t}" for t in TASKS] + [
        perturb_stage_name(cfg, t) for t in cfg.perturbed_tasks()
    ]
    return folders, sum(saved.get(s, 0.0) for s in stages)


def trained(
    arm: str, seed: int, root: Path, scale: X.Scale, folders: list[Path]
) -> tuple[PRISMConfig, float]:
    """The arm's run for ``seed`` in ``root/<arm>-s<seed>``, trained or resumed on ``folders``
    (a derived arm's after its start's run): its config and its training wall [s] (a DAgger
    round's rollouts included; a derived arm's start not)."""
    fields = ARMS[arm]
    out = root / f"{arm}-s{seed}"
    # images held in memory: at these sizes reading them from HDF5 halves the speed
    dataset = functools.partial(PrismDataset, folders, cache_images=True)
    if "start" not in fields:
        cfg = X.arm_config(fields, scale, seed, out)
        return cfg, X.train_or_resume(cfg, dataset, "onboard manipulation")
    start, _ = trained(fields["start"], seed, root, scale, folders)
    steps = scale.preset.train.steps
    if "dagger" in fields:
        rounds = DaggerConfig(
            policy=start.out,
            data=tuple(folders),
            out=out,
            task=MANIPULATION,
            episodes=scale.dagger_episodes,
            steps=steps,
            workers=scale.workers,
            cache_images=True,
            **fields["dagger"],
        )
        policy, cost = X.dagger_rounds(rounds)
        return load_policy(policy).config, cost
    cfg = dataclasses.replace(start, out=out, init=start.out, steps=steps, resume=True)
    return cfg, X.train_or_resume(cfg, dataset, "onboard manipulation")


def scored(run: Path, task: str, mode: str, evals: EvalConfig) -> dict[str, Any]:
    """``evaluate`` of ``run`` on the human design in ``mode`` with ``evals``' episodes, kept in
    ``run/evals/`` for its checkpoint."""
    config = dataclasses.replace(evals, mode=mode)
    return X.cached_evaluation(run, Morphology.human(), task, config, f"human_{task}", _summary)


def _summary(result: EvalResult) -> dict[str, Any]:
    """The rate, its interval and episodes, the wins, the median steps and the final and smallest
    task terms (``EvalResult.diagnostics``)."""
    return {
        **X.rate_summary(result),
        "wins": int(sum(result.successes)),
        "median_steps": float(np.median(result.steps)),
        **result.diagnostics(),
    }


def main(args: Args) -> dict[str, Any]:
    scale = X.chosen_scale(SCALES[args.scale], args.eval_seed, args.workers, args.image_size)
    root, results = X.run_folders(args.runs, NAME, args.scale)
    evals = scale.eval_config("onboard")
    demonstrations = scale.preset.collect.episodes
    validation = dataclasses.replace(evals, seed=args.select_seed, mode="onboard")
    t0 = time.perf_counter()
    rows = []
    for arm in args.arms:
        folders, collect_s = data_folders(arm, root, scale, args.insert_tol)
        runs: list[tuple[PRISMConfig, float]] = []
        candidates: dict[str, dict[str, Any]] = {}  # the snapshots of every seed, validated
        for seed in args.seeds:
            cfg, train_s = trained(arm, seed, root, scale, folders)
            runs.append((cfg, train_s))
            # an averaged run is also scored with its optimiser's weights, a chunked one with
            # each chunk's first action only and with an ensemble favouring the newer chunks:
            # the same training, acting otherwise (row "<arm>@raw", "@first", "@m-0.5")
            variants: list[tuple[str, dict[str, Any]]] = [("", {})]
            variants += [("@raw", {"weights": "raw"})] if cfg.ema_decay else []
            if cfg.model.action_chunk > 1:
                variants += [("@first", {"chunk_execute": "first"})]
                variants += [(f"@m{CHUNK_M_NEWER:g}", {"chunk_m": CHUNK_M_NEWER})]
            for suffix, variant in variants:
                row = {
                    "arm": arm + suffix,
                    "seed": seed,
                    "config": ARMS[arm] | variant,
                    "demonstrations_per_task": demonstrations,
                    "steps": cfg.steps,
                    "collect_min": collect_s / 60,
                    "train_min": train_s / 60,
                    "policy": str(cfg.out),
                }
                rows.append(scored_row(row, cfg.out, dataclasses.replace(evals, **variant)))
            if cfg.snapshot_every:  # the networks chosen among this seed's snapshots
                mine = {f"s{seed}/{p.name}": validated(p, validation) for p in snapshots(cfg.out)}
                candidates |= mine
                base = rows[-len(variants)] | {"seed": seed}
                rows += [
                    scored_row(chosen_row(base, mine, how, validation), None, evals)
                    for how in ("best", "per-task")
                ]
        if len(runs) > 1 and candidates:  # each task's network chosen among every seed's
            base = rows[-1] | {
                "seed": "+".join(str(s) for s in args.seeds),
                "train_min": sum(t for _, t in runs) / 60,
            }
            row = chosen_row(base, candidates, "per-task", validation, "@per-task-seeds")
            rows.append(scored_row(row, None, evals))
        if args.ensemble and len(runs) > 1:  # the seeds' networks acting together
            seeds = "+".join(str(s) for s in args.seeds)
            out = root / f"{arm}-ensemble-s{seeds.replace('+', '-')}"
            write_ensemble(out, [cfg.out for cfg, _ in runs])
            row = {
                "arm": f"{arm}+ensemble",
                "seed": seeds,
                "config": ARMS[arm] | {"ensemble": list(args.seeds)},
                "demonstrations_per_task": demonstrations,
                "steps": runs[0][0].steps,
                "collect_min": collect_s / 60,
                "train_min": sum(t for _, t in runs) / 60,
                "policy": str(out),
            }
            rows.append(scored_row(row, out, evals))
    sizes = {"dagger_episodes": scale.dagger_episodes}
    payload = X.result_payload(NAME, scale, sizes, rows, t0, design="human")
    write(results, payload, args.name)
    shown = DEFAULT_ARM if DEFAULT_ARM in args.arms else args.arms[0]
    print(f"onboard manipulation: {_line(next(r for r in rows if r['arm'] == shown))}")
    return payload


def validated(snapshot: Path, validation: EvalConfig) -> dict[str, Any]:
    """π_R's results on every task of ``snapshot`` (a run's kept step) on the validation
    episodes, and its folder."""
    results = {task: scored(snapshot, task, "onboard", validation) for task in TASKS}
    return {"policy": str(snapshot), **results}


def chosen_row(
    base: dict[str, Any],
    candidates: dict[str, dict[str, Any]],
    how: Literal["best", "per-task"],
    validation: EvalConfig,
    suffix: str | None = None,
) -> dict[str, Any]:
    """A row whose networks are chosen among ``candidates`` (``validated`` snapshots, keyed
    ``s<seed>/step-<N>``) by their validation wins: ``best`` the one with the most over pick,
    place and close for every task, ``per-task`` each task's own best; ties go to the later
    key. The row keeps every candidate's validation rates and which were chosen."""

    def most(tasks: tuple[str, ...]) -> str:  # the key with the most wins, the later on a tie
        return max(candidates, key=lambda k: (sum(candidates[k][t]["wins"] for t in tasks), k))

    if how == "best":
        chosen = dict.fromkeys(TASKS, most(MANIPULATION))
    else:
        chosen = {task: most((task,)) for task in TASKS}
    arm = base["arm"].split("@")[0]
    return {key: value for key, value in base.items() if key not in (*TASKS, "manipulation")} | {
        "arm": arm + (suffix or f"@{how}"),
        "config": base["config"] | {"choice": how},
        "policy": {task: candidates[key]["policy"] for task, key in chosen.items()},
        "selection": {
            "validation_seed": validation.seed,
            "episodes": validation.episodes,
            "chosen": chosen,
            "validation": {
                key: {task: c[task]["success"] for task in TASKS} for key, c in candidates.items()
            },
        },
    }


def scored_row(row: dict[str, Any], policy: Path | None, evals: EvalConfig) -> dict[str, Any]:
    """``row`` with ``policy``'s π_R and π_P results on every task (human design) and their pools
    over the manipulation tasks; printed as it is done. With ``policy`` None, each task's
    network is the one ``row["policy"]`` names for it (``chosen_row``)."""
    t_eval = time.perf_counter()
    for task in TASKS:
        network = Path(row["policy"][task]) if policy is None else policy
        row[task] = scored(network, task, "onboard", evals)
        row[f"{task} π_P"] = scored(network, task, "privileged", evals)
    row["eval_min"] = (time.perf_counter() - t_eval) / 60
    for suffix in ("", " π_P"):  # pooled over the three manipulation tasks
        pooled = [row[t + suffix] for t in MANIPULATION]
        row["manipulation" + suffix] = X.pool(pooled, per_row=False)
    print(f"onboard manipulation: {row['arm']} seed {row['seed']}: {_line(row)}", flush=True)
    return row


def _line(row: dict[str, Any]) -> str:
    rates = " ".join(f"{t} {row[t]['success']:.3f}" for t in MANIPULATION)
    return f"{rates} mean {row['manipulation']['success']:.3f}"


def _cell(result: dict[str, Any]) -> str:
    lo, hi = result["ci95"]
    return f"{result['success']:.3f} ({lo:.2f}–{hi:.2f})"


def write(results: Path, payload: dict[str, Any], name: str = NAME) -> None:
    """``<name>.json`` (every number), ``.md`` (the table) and ``.png`` (the bars)."""
    scale = payload["scale"]
    header = " | ".join(f"π_R {t}" for t in TASKS) + " | π_R manip. mean"
    header_p = " | ".join(f"π_P {t}" for t in TASKS)
    lines = [
        f"Scale `{scale['name']}`: {scale['episodes']} demonstrations per task (reach, pick, place, "
        f"close) on random designs, one network, {scale['image_size']}² images, {scale['steps']} "
        f"steps × {scale['batch_size']} (unless the row says otherwise); {scale['eval_episodes']} "
        f"held-out episodes per task (seeds from {payload['eval_seed']}) on the human design. "
        "Success with its 95 % Wilson interval; the manipulation mean pools pick, place and close.",
        "",
        f"| arm | seed | steps | {header} | {header_p} | collect [min] | train [min] |",
        "|---|---|---|" + "---|" * (2 * len(TASKS) + 1) + "---|---|",
    ]
    for r in payload["rows"]:
        cells = " | ".join(_cell(r[t]) for t in TASKS) + f" | {_cell(r['manipulation'])}"
        cells_p = " | ".join(f"{r[t + ' π_P']['success']:.3f}" for t in TASKS)
        lines.append(
            f"| {r['arm']} | {r['seed']} | {r['steps']} | {cells} | {cells_p} "
            f"| {r['collect_min']:.1f} | {r['train_min']:.1f} |"
        )
    X.write_table(results, name, payload, lines)
    fig = Figure(figsize=(max(6.0, 1.6 * len(payload["rows"])), 3.4))
    ax = fig.subplots()
    rows = payload["rows"]
    X.grouped_bars(
        ax,
        [f"{r['arm']}\ns{r['seed']}" for r in rows],
        {task: [r[task]["success"] for r in rows] for task in MANIPULATION},
        {task: [tuple(r[task]["ci95"]) for r in rows] for task in MANIPULATION},
    )
    ax.set_ylim(0, 1)
    ax.set_ylabel("π_R success, human design (95 % CI)")
    fig.savefig(results / f"{name}.png", dpi=110, bbox_inches="tight")
    chosen = [r for r in rows if "selection" in r and r["arm"].endswith("@per-task")]
    if chosen:
        selection_plot(chosen).savefig(results / f"{name}_select.png", dpi=110, bbox_inches="tight")


def selection_plot(rows: list[dict[str, Any]]) -> Figure:
    """π_R's validation success of every kept step, a panel per task and a line per seed."""
    fig = Figure(figsize=(3.2 * len(TASKS), 3.0))
    for ax, task in zip(fig.subplots(1, len(TASKS), sharey=True), TASKS, strict=True):
        for row in rows:
            rates = row["selection"]["validation"]
            steps = [int(key.split("step-")[1]) for key in rates]
            ax.plot(steps, [rates[key][task] for key in rates], marker="o", label=f"s{row['seed']}")
        ax.set_title(task)
        ax.set_xlabel("step")
        ax.set_ylim(0, 1)
    ax.legend(title="seed")
    fig.axes[0].set_ylabel(f"π_R validation success ({rows[0]['selection']['episodes']} ep.)")
    return fig


if __name__ == "__main__":
    main(tyro.cli(Args))
