"""Flat against pruned morphology search: the same design budget and surrogate, side by side.

Issue 14's measurement. Two studies run one after the other in fresh folders, with the same
``SearchConfig`` but for the pruner: the flat one evaluates every design on ``--episodes`` paired
episodes per task (``--pruner none``, what ``magic optimize`` does by default); the pruned one
evaluates it in rungs of ``--min-resource · --reduction-factor^k`` episodes and stops it when
Optuna's pruner (``--pruner halving`` or ``hyperband``) says so. Both use the same sampler and seed,
so both start from the same designs.

Then each search's top 3 complete designs (by search value) are re-evaluated on ``--held-out``
episodes that neither search saw (episode indices ``episodes … episodes + held_out - 1``, so seeds
``1e6 + seed + episodes …``), the same for every design. Printed: the env steps each search spent
and their ratio (target ≤ 1/4), and whether the pruned search's best design (best held-out rate of
its top 3) lies within the 95 % Wilson interval of the flat search's best, or above it (the target:
not worse beyond the noise, :func:`judge`). With several tasks
(``--task manipulation``), rates and intervals pool the episodes of all tasks.

The surrogate is the scripted expert by default (``--objective expert``, no training needed);
``--objective privileged|onboard --policy RUN`` uses a trained PRISM policy instead.

    python bench/bench_search.py [--budget 40] [--episodes 64] [--held-out 500] [--pruner halving]
        [--min-resource 4] [--reduction-factor 4] [--objective expert] [--policy RUN]
        [--task reach] [--image-size 64] [--parallel 1] [--seed 0] [--json PATH]
    python bench/bench_search.py --quick     # budget 6, 8 episodes, 16 held out: about a minute

Writes ``bench/results/bench_search.json`` (not with ``--quick``, unless ``--json`` is given).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import tempfile
import time
from pathlib import Path
from typing import Any

import optuna

from morphgym import LINKS, Morphology
from optimize.evaluate import EvalConfig, wilson_interval
from optimize.search import SearchConfig, run_study, surrogate_results

ROOT = Path(__file__).resolve().parent
FULL = {
    "budget": 40,
    "episodes": 64,
    "held_out": 500,
    "min_resource": 4,
    "reduction_factor": 4,
}
QUICK = {"budget": 6, "episodes": 8, "held_out": 16, "min_resource": 2, "reduction_factor": 2}
TOP = 3
TARGET_STEPS_RATIO = 0.25


def judge(flat_best: dict | None, pruned_best: dict | None, ratio: float) -> dict[str, Any]:
    """Issue 14's verdict from each search's best (its ``held_out`` rate and interval).

    The pruned search must find a design as good as the flat one's: its best's held-out rate lies
    within the flat best's 95 % interval, or above it (a better design is no loss; the issue's
    "within" read as "not worse beyond the noise"). Both readings are kept.
    """
    within = not_worse = None
    if flat_best and pruned_best:
        lo, hi = flat_best["held_out"]["interval"]
        rate = pruned_best["held_out"]["rate"]
        within, not_worse = bool(lo <= rate <= hi), bool(rate >= lo)
    return {
        "env_steps_ratio": ratio,
        "pruned_best_within_flat_interval": within,
        "pruned_best_not_below_flat_interval": not_worse,
        "same_best_design": None if within is None else flat_best["morph"] == pruned_best["morph"],  # type: ignore[index]
        "target_met": bool(not_worse) and ratio <= TARGET_STEPS_RATIO,
    }


def parse(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="the smallest settings (about a minute)")
    p.add_argument("--budget", type=int, help=f"designs per search ({FULL['budget']})")
    p.add_argument("--episodes", type=int, help=f"episodes per design, flat ({FULL['episodes']})")
    p.add_argument(
        "--held-out", type=int, help=f"episodes of the re-evaluation ({FULL['held_out']})"
    )
    p.add_argument("--min-resource", type=int, help=f"first rung ({FULL['min_resource']})")
    p.add_argument("--reduction-factor", type=int, help=f"η ({FULL['reduction_factor']})")
    p.add_argument("--pruner", choices=["halving", "hyperband"], default="halving")
    p.add_argument("--objective", choices=["expert", "privileged", "onboard"], default="expert")
    p.add_argument("--policy", type=Path, help="PRISM run or checkpoint (privileged, onboard)")
    p.add_argument("--task", choices=["reach", "manipulation", "all"], default="reach")
    p.add_argument("--sampler", choices=["tpe", "gp", "cmaes", "random"], default="tpe")
    p.add_argument("--image-size", type=int, default=64, help="onboard image side; the policy's")
    p.add_argument("--parallel", type=int, default=1, help="designs at once in each search")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", type=Path, help="where to write the figures")
    args = p.parse_args(argv)
    for key, value in (QUICK if args.quick else FULL).items():
        if getattr(args, key) is None:
            setattr(args, key, value)
    if args.json is None and not args.quick:
        args.json = ROOT / "results" / "bench_search.json"
    return args


def run_search(cfg: SearchConfig) -> tuple[optuna.Study, float]:
    t0 = time.perf_counter()
    study = run_study(cfg)
    return study, time.perf_counter() - t0


def top_designs(study: optuna.Study) -> list[optuna.trial.FrozenTrial]:
    complete = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    return sorted(complete, key=lambda t: float(t.value or 0.0), reverse=True)[:TOP]


def held_out(
    cfg: SearchConfig, params: dict[str, float], n: int, cache: dict[tuple, dict[str, Any]]
) -> dict[str, Any]:
    """Pooled successes of a design on ``n`` episodes per task after the search's own episodes."""
    key = tuple(params[k] for k in LINKS)
    if key not in cache:
        # one design at a time: its episodes on as many workers as the search ran designs at once
        workers = max(cfg.eval.workers, cfg.parallel)
        wide = dataclasses.replace(cfg, eval=dataclasses.replace(cfg.eval, workers=workers))
        results = surrogate_results(wide, Morphology.from_any(params), n, first=cfg.episodes)
        k = sum(sum(r.successes) for r in results.values())
        total = sum(len(r.successes) for r in results.values())
        cache[key] = {
            "successes": k,
            "episodes": total,
            "rate": k / total,
            "interval": wilson_interval(k, total),
            "env_steps": sum(sum(r.steps) for r in results.values()),
        }
    return cache[key]


def main(argv: list[str] | None = None) -> dict[str, Any]:
    args = parse(argv)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    base = SearchConfig(
        policy=args.policy,
        task=args.task,
        objective=args.objective,
        budget=args.budget,
        parallel=args.parallel,
        sampler=args.sampler,
        episodes=args.episodes,
        min_resource=args.min_resource,
        reduction_factor=args.reduction_factor,
        eval=EvalConfig(image_size=args.image_size),
        seed=args.seed,
    )
    searches: dict[str, dict[str, Any]] = {}
    cache: dict[tuple, dict[str, Any]] = {}
    with tempfile.TemporaryDirectory(prefix="bench_search_") as tmp:
        for name, pruner in (("flat", "none"), ("pruned", args.pruner)):
            cfg = dataclasses.replace(base, pruner=pruner, out=Path(tmp) / name)  # type: ignore[arg-type]
            print(f"bench_search: {name} search ({pruner}), rungs {cfg.rungs}")
            study, wall = run_search(cfg)
            states = [t.state.name.lower() for t in study.trials]
            top: list[dict[str, Any]] = [
                {
                    "trial": t.number,
                    "search_value": t.value,
                    "morph": {k: t.params[k] for k in LINKS},
                    "held_out": held_out(cfg, t.params, args.held_out, cache),
                }
                for t in top_designs(study)
            ]
            steps = sum(t.user_attrs.get("env_steps", 0) for t in study.trials)
            searches[name] = {
                "pruner": pruner,
                "rungs": list(cfg.rungs),
                "wall_s": round(wall, 1),
                "trials": len(states),
                "complete": states.count("complete"),
                "pruned": states.count("pruned"),
                "failed": states.count("fail"),
                "env_steps": steps,
                "episodes_per_task": sum(t.user_attrs.get("episodes", 0) for t in study.trials),
                "top": top,
                "best": max(top, key=lambda r: r["held_out"]["rate"]) if top else None,
            }
    flat, pruned = searches["flat"], searches["pruned"]
    ratio = pruned["env_steps"] / flat["env_steps"] if flat["env_steps"] else float("nan")
    verdict = judge(flat["best"], pruned["best"], ratio)
    report(args, searches, verdict)
    out = {
        "config": {k: str(v) if isinstance(v, Path) else v for k, v in vars(args).items()},
        "machine": {"cpus": os.cpu_count(), "platform": platform.platform()},
        "load_average": os.getloadavg(),
        "held_out_env_steps": sum(r["env_steps"] for r in cache.values()),
        "searches": searches,
        **verdict,
    }
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(out, indent=2))
        print(f"bench_search: wrote {args.json}")
    return out


def report(args: argparse.Namespace, searches: dict[str, Any], verdict: dict[str, Any]) -> None:
    print(
        f"\nbench_search: {args.budget} designs per search, {args.task}, objective "
        f"{args.objective}, {args.episodes} episodes flat, {args.held_out} held-out episodes; "
        f"load average {os.getloadavg()[0]:.2f}\n"
    )
    print(
        "| search | rungs | complete | pruned | failed | env steps | wall [s] "
        "| best (held out) | held-out rate [95 %] |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for name, s in searches.items():
        best = s["best"]
        cell = "—"
        if best is not None:
            lo, hi = best["held_out"]["interval"]
            cell = f"{best['held_out']['rate']:.3f} [{lo:.3f}, {hi:.3f}]"
        trial = "—" if best is None else f"trial {best['trial']} ({best['search_value']:.3f})"
        rungs = "→".join(map(str, s["rungs"]))
        print(
            f"| {name} | {rungs} | {s['complete']} | {s['pruned']} | {s['failed']} "
            f"| {s['env_steps']:,} | {s['wall_s']} | {trial} | {cell} |"
        )
    for name, s in searches.items():
        for r in s["top"]:
            h = r["held_out"]
            print(
                f"  {name} top: trial {r['trial']}, search {r['search_value']:.3f}, held out "
                f"{h['successes']}/{h['episodes']}"
            )
    print(
        f"\nenv steps pruned / flat: {verdict['env_steps_ratio']:.3f} "
        f"(target <= {TARGET_STEPS_RATIO}); pruned best within the flat best's interval: "
        f"{verdict['pruned_best_within_flat_interval']}, not below it: "
        f"{verdict['pruned_best_not_below_flat_interval']}; same design: "
        f"{verdict['same_best_design']}; target met: {verdict['target_met']}"
    )


if __name__ == "__main__":
    main()
