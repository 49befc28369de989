"""The experiments' stages: the base run, the policies of each training seed, the searches, the
targeted policies π^T and the cached held-out evaluations that every table reads.

Every stage skips work already on disk, so a rerun after a kill resumes and a second experiment
reuses the first one's runs. Every evaluation runs on *held-out* episode seeds (from
:data:`~optimize.evaluate.HELD_OUT_SEED`), so no policy is scored on its own demonstrations.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from morphgym import Morphology
from morphgym.constants import CAMERA_PARAMS
from optimize.app.config import RunConfig
from optimize.evaluate import EvalConfig, EvalResult, evaluate
from optimize.experiments.scale import Scale
from optimize.experiments.stats import pool, rate_summary


def base_run(scale: Scale) -> Path:
    """``magic run`` at this scale (reach): the cross-design policy and the π_R search."""
    from optimize.app.pipeline import run

    cfg = scale.base
    run(cfg, stages=("collect", "train", "search"))
    return cfg.out


def train_or_resume(cfg: Any, dataset: Callable[[], Any], who: str) -> float:
    """Trains (or resumes) the PRISM run ``cfg`` (a ``PRISMConfig``) on ``dataset()``, which is made
    only when there is training to do; a finished run of another configuration is an error, never
    reused. Returns the run's training wall [s] as its ``metrics.jsonl`` recorded it."""
    from prism import Trainer, load_policy
    from prism.trainer import resumed_config

    done = False
    if (cfg.out / "checkpoint.pt").exists():
        saved = load_policy(cfg.out)
        resumed_config(saved.config, cfg)
        done = saved.step >= cfg.steps
    if not done:
        print(f"{who}: training {cfg.out} ({cfg.steps} steps)", flush=True)
        Trainer(cfg).fit(dataset())
    records = [json.loads(x) for x in (cfg.out / "metrics.jsonl").read_text().splitlines()]
    return max(r.get("time_s", 0.0) for r in records)


def seed_policies(scale: Scale, cfg: RunConfig) -> list[Path]:
    """The run ``cfg``'s policy for each of the scale's training seeds (``cfg.seed``, +1, …),
    all on ``cfg``'s data: ``<out>/policy`` (the run's own, trained by its stages before) and
    ``<out>/policy-s<seed>`` for the others, trained here or resumed."""
    from optimize.app.pipeline import StageTimer, collect_stage, train_stage

    timer = StageTimer({})
    policies = [cfg.out / "policy"]
    if scale.train_seeds > 1:
        folders = collect_stage(cfg, timer)  # on disk already: skipped, named
        for seed in range(cfg.seed + 1, cfg.seed + scale.train_seeds):
            policies.append(train_stage(cfg, folders, timer, seed=seed))
    return policies


def search_designs(
    scale: Scale,
    policy: Path,
    out: Path,
    task: str,
    objective: str,
    budget: int,
    episodes: int,
    score: str = "success",
    run: RunConfig | None = None,
    **settings: Any,
) -> dict[str, Any]:
    """A search with ``policy`` (resumed if ``out`` holds one), run as the search of ``run`` (by
    default the base run, ``scale.base``) but for ``task``, ``objective``, ``budget``,
    ``episodes``, ``score`` and any other search ``settings`` (``top_k=3``, ``pruner="none"``,
    ``design="both"``); returns its ``best.json``."""
    from optimize.search import search

    best = out / "best.json"
    if best.exists():
        done = json.loads(best.read_text())
        if done["complete"] + (done.get("pruned") or 0) >= budget:  # pruned: finished too
            print(f"experiments: search in {out} already done, skipping")
            return done
    changed: dict[str, Any] = {
        "task": task,
        "objective": objective,
        "budget": budget,
        "episodes": episodes,
        "score": score,
        **settings,
    }
    return search(
        (scale.base if run is None else run).updated(search=changed).search_config(policy, out)
    )


def best_design(best: dict[str, Any]) -> Morphology:
    """The design a search names: the first of its re-evaluated top k."""
    return Morphology.from_any(best["top_k"][0]["morph"])


def design_key(design: Morphology) -> str:
    """A folder name for a design: ``human``, or its link deltas in mm (equal designs share runs),
    then, where the camera moved off today's mount, ``_cam`` and its deltas in mm and mrad."""
    deltas = design.to_dict()
    links = "_".join(f"{k[:2]}{round(v * 1000):+d}" for k, v in deltas.items())
    key = "human" if all(abs(v) < 5e-4 for v in deltas.values()) else links
    if design.default_camera:
        return key
    mount = "_".join(f"{k[7:9]}{round(getattr(design, k) * 1000):+d}" for k in CAMERA_PARAMS)
    return f"{key}_cam_{mount}"


def targeted_policies(scale: Scale, design: Morphology, episodes: int) -> list[Path]:
    """π^T, one per training seed (:func:`seed_policies`): PRISM trained on ``episodes`` reach
    demonstrations of ``design`` alone (the same demonstrations for every seed)."""
    from optimize.app.pipeline import StageTimer, collect_stage, train_stage

    cfg = scale.base.updated(
        out=scale.root / "targeted" / design_key(design) / f"n{episodes}",
        collect={"episodes": episodes, "morph": json.dumps(design.to_dict())},
        train={"steps": scale.target_train_steps},
    )
    timer = StageTimer({})
    folders = collect_stage(cfg, timer)
    train_stage(cfg, folders, timer)
    return seed_policies(scale, cfg)


def success(
    scale: Scale,
    policy: Path | None,
    design: Morphology,
    task: str = "reach",
    mode: str = "onboard",
) -> dict[str, Any]:
    """Success of ``policy`` on ``design`` over the scale's held-out evaluation episodes
    (:func:`rate_summary`), kept beside the policy by :func:`cached_evaluation` (keyed by design,
    task, mode and episodes), so a rerun that only redraws a figure does not evaluate again, and a
    retrained policy is evaluated afresh. The expert (``policy`` None) is evaluated every time.
    """
    config = scale.eval_config(mode)
    if policy is not None and (Path(policy) / "checkpoint.pt").exists():
        stem = f"{design_key(design)}_{task}"
        return cached_evaluation(
            Path(policy), design, task, config, stem, rate_summary, keys=("timed",)
        )
    path = None if policy is None else str(policy)
    return rate_summary(evaluate(path, design, task, config=config))


def pooled_success(
    scale: Scale,
    policies: Sequence[Path],
    design: Morphology,
    task: str = "reach",
    mode: str = "onboard",
) -> dict[str, Any]:
    """:func:`success` of each policy (one per training seed) on the same held-out episodes,
    pooled: the successes over all of them, the Wilson interval of that count (``ci95``), the
    timed rate's mean, and each seed's rate (``per_seed``)."""
    rows = [success(scale, p, design, task, mode) for p in policies]
    return pool(rows)


def cached_evaluation(
    policy: Path,
    design: Morphology,
    task: str,
    config: EvalConfig,
    stem: str,
    summary: Callable[[EvalResult], dict[str, Any]],
    keys: Sequence[str] = (),
) -> dict[str, Any]:
    """``summary`` of :func:`evaluate` of ``policy`` (a PRISM run, or an ensemble folder whose
    stamp is its members') on ``design`` and ``task``,
    kept beside the policy: ``<policy>/evals/<stem>_<mode>_<episodes>_<seed>.json`` (``stem`` names
    the design, and the task where there are several; ``_raw`` or ``_ema`` follows the mode when
    ``config.weights`` names them, ``_first`` when ``config.chunk_execute`` is ``first``,
    ``_m<m>`` for a ``config.chunk_m``), with the size and modification time of the policy's
    ``checkpoint.pt``. A later call for the same checkpoint reads the file back; one for a
    retrained policy evaluates afresh, and so does one whose kept summary lacks one of ``keys``
    (written before the summary had it).
    """
    from prism.policy import ensemble_members

    members = ensemble_members(policy)  # an ensemble's stamp is its members'
    files = [m if m.is_file() else m / "checkpoint.pt" for m in members or [policy]]
    stamps = [f.stat() for f in files]
    stamp: list[Any] = [[s.st_size, s.st_mtime_ns] for s in stamps]
    stamp = stamp if members else stamp[0]
    weights = "" if config.weights == "auto" else f"_{config.weights}"
    weights += "" if config.chunk_execute == "ensemble" else f"_{config.chunk_execute}"
    weights += "" if config.chunk_m is None else f"_m{config.chunk_m:g}"
    cache = policy / "evals" / f"{stem}_{config.mode}{weights}_{config.episodes}_{config.seed}.json"
    if cache.exists():
        saved = json.loads(cache.read_text())
        if saved.get("checkpoint") == stamp and all(k in saved["result"] for k in keys):
            return saved["result"]
    out = summary(evaluate(str(policy), design, task, config=config))
    cache.parent.mkdir(exist_ok=True)
    tmp = cache.with_suffix(".tmp")
    tmp.write_text(json.dumps({"checkpoint": stamp, "result": out}))
    tmp.replace(cache)
    return out


def occlusion(scale: Scale, design: Morphology, episodes: int = 8) -> dict[str, float | None]:
    """Per task, the share of the task target the design's own body hides from its onboard camera.

    ``magic inspect``'s occlusion rate over ``episodes`` expert episodes per task; its quality sheet
    (renders included) is kept in ``inspect/<design>/`` and reused.
    """
    from morphgym.inspection import InspectConfig, inspect

    out = scale.root / "inspect" / design_key(design)
    sheet_path = out / "sheet.json"
    if sheet_path.exists() and json.loads(sheet_path.read_text()).get("episodes") == episodes:
        sheet = json.loads(sheet_path.read_text())
    else:
        sheet = inspect(
            InspectConfig(
                morph=json.dumps(design.design_dict()),
                out=out,
                episodes=episodes,
                image_size=scale.image_size,
            )
        )
        sheet_path.write_text(json.dumps({**sheet, "episodes": episodes}, indent=2))
    return {task: row["occlusion_rate"] for task, row in sheet["tasks"].items()}


def random_designs(count: int, seed: int = 12345) -> list[Morphology]:
    """``count`` designs drawn uniformly from the delta ranges (Algorithm 1's distribution)."""
    rng = np.random.default_rng(seed)
    return [Morphology.sample(rng) for _ in range(count)]
