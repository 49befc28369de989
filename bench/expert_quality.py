"""Expert quality: success rate and failure reasons of the scripted experts over seeded episodes.

For each task, at the human-expert design and at designs drawn uniformly from the full range
(``morph="random"``: episode seed s draws the design), runs ``--episodes`` seeded episodes and prints
the table; writes JSON to ``--json``. Targets (issue 3): human >= 95 % reach and >= 90 % pick, place,
close; random designs >= 70 % reach and >= 60 % on each manipulation task.

    python bench/expert_quality.py --episodes 100 --workers 2
"""

from __future__ import annotations

import argparse
import collections
import concurrent.futures as cf
import json
import multiprocessing as mp
import time
from pathlib import Path

TARGETS = {("reach", "human"): 0.95, ("reach", "random"): 0.70}
for _task in ("pick", "place", "close"):
    TARGETS[(_task, "human")], TARGETS[(_task, "random")] = 0.90, 0.60


def run_case(
    task: str, morph: str, seeds: list[int], schedule: str = "fast"
) -> list[tuple[int, str | None]]:
    import gymnasium as gym

    import morphgym
    from morphgym.collect import parse_morph, run_episode

    env = gym.make(morphgym.ENV_IDS[task], morph=parse_morph(morph), image_size=32)
    expert = morphgym.make_expert(env, rotation_schedule=schedule)  # type: ignore[arg-type]
    out = []
    for seed in seeds:
        episode, _ = run_episode(env, expert, seed)
        out.append(
            (len(episode), None if episode.success else (expert.result.failure or "timeout"))
        )
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--json", type=Path, default=Path("bench/results/expert_quality.json"))
    parser.add_argument("--rotation-schedule", choices=["fast", "slerp"], default="fast")
    parser.add_argument("--tasks", nargs="+", default=["reach", "pick", "place", "close"])
    args = parser.parse_args()
    cases = [(t, m) for t in args.tasks for m in ("human", "random")]
    chunks = 4
    t0 = time.perf_counter()
    results: dict[tuple[str, str], list] = collections.defaultdict(list)
    with cf.ProcessPoolExecutor(args.workers, mp_context=mp.get_context("spawn")) as pool:
        futures = {}
        for task, morph in cases:
            seeds = list(range(args.episodes))
            for c in range(chunks):
                chunk = seeds[c::chunks]
                future = pool.submit(run_case, task, morph, chunk, args.rotation_schedule)
                futures[future] = (task, morph)
        for future in cf.as_completed(futures):
            results[futures[future]] += future.result()
    wall = time.perf_counter() - t0
    rows, table = [], []
    header = f"{'task':<6} {'design':<7} {'success':>8} {'target':>7}  {'mean steps':>10}  failures"
    for task, morph in cases:
        outcomes = results[(task, morph)]
        rate = sum(r is None for _, r in outcomes) / len(outcomes)
        reasons = dict(collections.Counter(r for _, r in outcomes if r))
        steps = sum(n for n, _ in outcomes) / len(outcomes)
        target = TARGETS[(task, morph)]
        rows.append(
            {
                "task": task,
                "design": morph,
                "episodes": len(outcomes),
                "success": rate,
                "target": target,
                "met": rate >= target,
                "mean_steps": steps,
                "failures": reasons,
            }
        )
        table.append(f"{task:<6} {morph:<7} {rate:>7.0%} {target:>7.0%}  {steps:>10.1f}  {reasons}")
    print(header)
    print("\n".join(table))
    total_steps = sum(n for v in results.values() for n, _ in v)
    print(f"{total_steps} steps in {wall:.0f} s with {args.workers} workers")
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(
        json.dumps(
            {
                "rows": rows,
                "wall_s": wall,
                "workers": args.workers,
                "date": time.strftime("%Y-%m-%d"),
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
