"""Collection, evaluation, training and memory: the stages after the env step, as ratios of one run.

- **Collection** (issue 7: ≥ 1.8× on 2 workers). ``morphgym.collect`` of ``--episodes`` successful
  reach demonstrations on random designs (Algorithm 1: a new design every attempt) at 150², with 1
  and with 2 workers, successes per minute from its summary (pool start-up included), of the code
  as it is (the fixes of docs/performance.md are in the package).
- **Evaluation** (≥ 0.85×). ``optimize.evaluate`` of a PRISM policy (``mode="onboard"``,
  ``--eval-envs`` envs stepped together, batched inference, one torch thread as the evaluator sets
  it) at each of ``--precisions`` against the same envs, seeds and episode lengths stepped alone
  with random actions: episodes per second, in ``--eval-repeats`` alternated rounds (wall and CPU
  ratios within a round, median over rounds). It also splits the evaluator's time into
  ``Policy.act`` and the rest, and prints the cap that ``act`` and the env step timed alone allow.
  The policy is trained here for a few steps on a few demonstrations (its quality does not matter)
  unless ``--policy`` names one.
- **Training** (≥ 0.90). Read from ``bench/results/bench_prism_pipeline.json``, written by
  ``python bench/bench_prism_pipeline.py --json bench/results/bench_prism_pipeline.json``
  (``--train`` runs it here first, ~4 min).
- **Memory**: peak RSS of a collection worker (the 1-worker collection process, and the largest
  worker of the 2-worker pool) and of a training run at the quick scale of ``magic run`` (64²,
  batch 64, encoder small, 2 DataLoader workers).

Every measurement runs in a child process of its own, so its peak RSS is its own.

    python bench/bench_pipeline.py [--episodes 32] [--repeats 1] [--eval-episodes 8] [--eval-envs 8]
        [--eval-repeats 3] [--precisions float32 bfloat16] [--only collection|evaluation|memory]

Writes ``bench/results/bench_pipeline.json``; docs/performance.md holds the latest table.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent
TARGETS = {"collection_2_over_1": 1.8, "eval_over_env": 0.85, "train_pipeline": 0.90}


def _peak_rss_mib() -> dict[str, float]:
    """Peak RSS [MiB] of this process and of its largest finished child (Linux: ru_maxrss in KiB)."""
    own = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    children = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    return {"self_MiB": round(own, 1), "largest_child_MiB": round(children, 1)}


# ------------------------------------------------------------------------- children (one job each)
def child_collect(out: str, episodes: int, workers: int, image_size: int, task: str) -> dict:
    from morphgym.collect import CollectConfig, collect

    cfg = CollectConfig(
        task=task,
        episodes=episodes,
        morph="random",
        workers=workers,
        out=Path(out),
        image_size=image_size,
        unit_size=4,
    )
    summary = collect(cfg)
    from morphgym.dataset import read_shard_attrs, shard_paths

    busy = sum(float(read_shard_attrs(p)["wall_s"]) for p in shard_paths(cfg.out))
    return {
        "kept_units_busy_s": busy,
        "episodes": summary["episodes"],
        "attempts": summary["attempts"],
        "wall_s": summary["wall_s"],
        "steps_per_s": summary["steps_per_s"],
        "successes_per_min": summary["successes_per_min"],
        **_peak_rss_mib(),
    }


def child_train(data: str, out: str, steps: int, batch_size: int, workers: int) -> dict:
    from prism.cli import train_main

    t0 = time.perf_counter()
    argv = [
        "--data",
        data,
        "--out",
        out,
        "--steps",
        str(steps),
        "--batch-size",
        str(batch_size),
        "--num-workers",
        str(workers),
        "--no-progress",
        "--checkpoint-every",
        "0",
    ]
    status = train_main(argv)
    if status:
        raise RuntimeError(f"magic train {' '.join(argv)} exited {status}")
    records = [json.loads(line) for line in (Path(out) / "metrics.jsonl").read_text().splitlines()]
    return {"wall_s": time.perf_counter() - t0, "last": records[-1], **_peak_rss_mib()}


def _envs_alone(morph: tuple, lengths: dict[int, int], envs: int, image_size: int) -> None:
    """The evaluator's envs, seeds and episode lengths, stepped with random actions."""
    import numpy as np

    import morphgym

    vec = morphgym.make_vec(morphgym.ENV_IDS["reach"], [morph] * envs, image_size=image_size)
    sub = vec.envs
    queue = list(lengths)
    slots: list[list[int] | None] = [None] * envs  # [seed, steps left]
    rng = np.random.default_rng(0)
    for i in range(envs):
        seed = queue.pop(0)
        sub[i].reset(seed=seed)
        slots[i] = [seed, lengths[seed]]
    low, high = sub[0].action_space.low, sub[0].action_space.high
    while any(s is not None for s in slots):
        for i, slot in enumerate(slots):
            if slot is None:
                continue
            sub[i].step(rng.uniform(low, high).astype(np.float32))
            slot[1] -= 1
            if slot[1] == 0:
                if queue:
                    seed = queue.pop(0)
                    sub[i].reset(seed=seed)
                    slots[i] = [seed, lengths[seed]]
                else:
                    slots[i] = None
    vec.close()


def _timed(fn: Any) -> tuple[Any, float, float]:
    """(result, wall s, CPU s of this process: every thread, llvmpipe's included)."""
    wall, cpu = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - wall, time.process_time() - cpu


def _median_ms(fn: Any, n: int = 100) -> float:
    import numpy as np

    for _ in range(3):
        fn()
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times)) * 1e3


def _cap(policy: str, image_size: int, envs: int, precision: str) -> dict[str, float]:
    """What the model allows: env step [ms] against `Policy.act` per observation at batch `envs`."""
    import gymnasium as gym
    import numpy as np
    import torch

    import morphgym  # noqa: F401  (registers the ids)
    from optimize.evaluate import _stack
    from prism import load_policy

    torch.set_num_threads(1)
    pol = load_policy(policy, precision=precision)  # type: ignore[arg-type]
    env = gym.make("MorphReach-v0", image_size=image_size)
    obs, _ = env.reset(seed=0)
    batch = _stack([obs] * envs)
    act_ms = _median_ms(lambda: pol.act(batch)) / envs
    rng = np.random.default_rng(0)
    low, high = env.action_space.low, env.action_space.high
    step_ms = _median_ms(lambda: env.step(rng.uniform(low, high).astype(np.float32)))
    env.close()
    return {"act_ms_per_obs": act_ms, "step_ms": step_ms, "cap": step_ms / (step_ms + act_ms)}


def child_eval(
    policy: str, episodes: int, image_size: int, envs: int, repeats: int, precisions: list[str]
) -> dict:
    """The evaluator at each precision, then the same envs stepped alone with random actions for
    as many steps; ``repeats`` rounds, the order within a round rotating. Ratios of wall and of
    CPU time are taken within a round, then their median over rounds."""
    import numpy as np
    import torch

    import prism.policy
    from optimize.evaluate import evaluate

    # Time spent in Policy.act inside the evaluator, so that the report can split the evaluator's
    # time into inference and the rest (the envs, stepped with the policy's actions).
    act, acting = prism.policy.Policy.act, [0.0]

    def timed_act(self: Any, *a: Any, **k: Any) -> Any:
        t0 = time.perf_counter()
        try:
            return act(self, *a, **k)
        finally:
            acting[0] += time.perf_counter() - t0

    prism.policy.Policy.act = timed_act  # type: ignore[method-assign]

    def run_eval(precision: str) -> Any:
        acting[0] = 0.0
        return evaluate(
            policy,
            None,
            "reach",
            episodes,
            mode="onboard",
            envs_per_worker=envs,
            image_size=image_size,
            precision=precision,  # type: ignore[arg-type]
        )

    first = run_eval(precisions[0])  # loads the policy once; its lengths fix the envs' episodes
    lengths = dict(zip(first.seeds, first.steps))
    envs = min(envs, len(first.seeds))  # as many envs as the evaluator made
    jobs = [*precisions, "envs alone"]
    rounds = []
    for r in range(repeats):
        row: dict[str, Any] = {}
        for job in jobs[r % len(jobs) :] + jobs[: r % len(jobs)]:
            if job == "envs alone":
                _, wall, cpu = _timed(lambda: _envs_alone(first.morph, lengths, envs, image_size))
            else:
                result, wall, cpu = _timed(lambda job=job: run_eval(job))
                row[f"{job} success_rate"] = result.success_rate
            row[job] = {"wall_s": wall, "cpu_s": cpu, "act_s": acting[0]}
        rounds.append(row)
    out: dict[str, Any] = {
        "episodes": len(first.seeds),
        "envs": envs,
        "env_steps": int(sum(first.steps)),
        "repeats": repeats,
        "torch_threads": torch.get_num_threads(),
        "rounds": rounds,
    }
    for precision in precisions:
        out[precision] = {
            f"ratio_{clock}": float(
                np.median(
                    [
                        row["envs alone"][f"{clock}_s"] / row[precision][f"{clock}_s"]
                        for row in rounds
                    ]
                )
            )
            for clock in ("wall", "cpu")
        } | {
            "eval_episodes_per_s": len(first.seeds)
            / float(np.median([row[precision]["wall_s"] for row in rounds])),
            "success_rate": rounds[0][f"{precision} success_rate"],
            # The evaluator's envs (its time less Policy.act) against the envs alone, in wall time:
            # below 1 when the policy's actions make the episodes dearer to simulate and render.
            "ratio_wall_without_act": float(
                np.median(
                    [
                        row["envs alone"]["wall_s"]
                        / (row[precision]["wall_s"] - row[precision]["act_s"])
                        for row in rounds
                    ]
                )
            ),
            "act_share": float(
                np.median([row[precision]["act_s"] / row[precision]["wall_s"] for row in rounds])
            ),
            **_cap(policy, image_size, envs, precision),
        }
    out["env_alone_episodes_per_s"] = len(first.seeds) / float(
        np.median([row["envs alone"]["wall_s"] for row in rounds])
    )
    return out | _peak_rss_mib()


CHILDREN = {"collect": child_collect, "train": child_train, "eval": child_eval}


def run_child(job: str, **kwargs: Any) -> dict:
    """Runs ``job`` in a fresh interpreter (so that its peak RSS is its own)."""
    cmd = [sys.executable, str(Path(__file__).resolve()), "--child", job, json.dumps(kwargs)]
    run = subprocess.run(cmd, capture_output=True, text=True)
    if run.returncode != 0:
        raise RuntimeError(f"{job} {kwargs} failed:\n{run.stderr[-3000:]}")
    return json.loads(run.stdout.strip().splitlines()[-1])


# ------------------------------------------------------------------------------------- stages
def bench_collection(tmp: Path, episodes: int, image_size: int, repeats: int) -> dict[str, Any]:
    """1 and 2 workers, alternated ``repeats`` times; the best run of each is kept (the least
    disturbed on a shared machine), all runs are in ``runs``."""
    runs: dict[str, list[dict]] = {"1_workers": [], "2_workers": []}
    for repeat in range(repeats):
        for workers in (1, 2):
            row = run_child(
                "collect",
                out=str(tmp / f"collect_{workers}_{repeat}"),
                episodes=episodes,
                workers=workers,
                image_size=image_size,
                task="reach",
            )
            row["load"] = round(os.getloadavg()[0], 1)
            runs[f"{workers}_workers"].append(row)
    best = {k: max(v, key=lambda r: r["successes_per_min"]) for k, v in runs.items()}
    one, two = best["1_workers"], best["2_workers"]
    return {
        **best,
        "ratio_2_over_1": two["successes_per_min"] / one["successes_per_min"],
        "runs": runs,
        "target": TARGETS["collection_2_over_1"],
    }


def tiny_policy(tmp: Path, image_size: int) -> str:
    """A PRISM policy trained for a few steps on 4 human-design reach demonstrations."""
    data, run = tmp / "policy_data", tmp / "policy"
    run_child("collect", out=str(data), episodes=4, workers=1, image_size=image_size, task="reach")
    run_child("train", data=str(data), out=str(run), steps=4, batch_size=16, workers=0)
    return str(run)


def bench_memory_training(tmp: Path, steps: int) -> dict:
    data = tmp / "quick_data"
    run_child("collect", out=str(data), episodes=8, workers=1, image_size=64, task="reach")
    row = run_child(
        "train", data=str(data), out=str(tmp / "quick_run"), steps=steps, batch_size=64, workers=2
    )
    return {
        "scale": "quick: 64², batch 64, encoder small, 2 DataLoader workers",
        "steps": steps,
        **row,
    }


def training_figures(run_it: bool) -> dict | None:
    path = ROOT / "results" / "bench_prism_pipeline.json"
    if run_it:
        subprocess.run(
            [sys.executable, str(ROOT / "bench_prism_pipeline.py"), "--json", str(path)], check=True
        )
    if not path.exists():
        return None
    figures = json.loads(path.read_text())
    return {
        k: figures[k]
        for k in (
            "date",
            "device",
            "samples_per_s_model_alone",
            "samples_per_s_full_step",
            "ratio",
            "ratio_median_of_pairs",
        )
    }


# ------------------------------------------------------------------------------------- report
def print_report(r: dict[str, Any]) -> None:
    size = r["args"]["image_size"]
    c = r.get("collection")
    if c:
        print(f"\nCollection: reach, random designs, {size}², successes per minute")
        print(f"  {'1 worker':>9} {'2 workers':>10} {'2 / 1':>7} {'target':>7}")
        one, two = c["1_workers"], c["2_workers"]
        print(
            f"  {one['successes_per_min']:9.1f} {two['successes_per_min']:10.1f} "
            f"{c['ratio_2_over_1']:7.2f} {c['target']:7.2f}"
        )
        for w, row in (("1", one), ("2", two)):
            busy = row["kept_units_busy_s"] / row["wall_s"]
            print(f"  {w} worker(s): {row['wall_s']:.1f} s wall, units busy {busy:.2f}x wall")
    e = r.get("evaluation")
    if e:
        print(
            f"\nEvaluation: reach, {e['episodes']} episodes ({e['env_steps']} steps), {e['envs']} envs "
            f"stepped together, {size}², median of {e['repeats']} alternated rounds"
        )
        print(f"  envs alone: {e['env_alone_episodes_per_s']:.3f} episodes/s")
        print(
            f"  {'precision':>10} {'episodes/s':>11} {'ratio wall':>11} {'ratio CPU':>10} "
            f"{'act ms/obs':>11} {'step ms':>8} {'cap':>6} {'act share':>10} {'w/o act':>8} "
            f"{'success':>8} {'target':>7}"
        )
        for precision in ("float32", "bfloat16"):
            x = e.get(precision)
            if x:
                print(
                    f"  {precision:>10} {x['eval_episodes_per_s']:11.3f} {x['ratio_wall']:11.3f} "
                    f"{x['ratio_cpu']:10.3f} {x['act_ms_per_obs']:11.3f} {x['step_ms']:8.3f} "
                    f"{x['cap']:6.3f} {x['act_share']:10.3f} {x['ratio_wall_without_act']:8.3f} "
                    f"{x['success_rate']:8.3f} {TARGETS['eval_over_env']:7.2f}"
                )
        print(
            "  cap = step / (step + act per observation), both timed alone: the ratio if nothing "
            "else cost time\n  act share = the evaluator's time in Policy.act; w/o act = envs "
            "alone / (evaluator - Policy.act): its envs, stepped with the policy's actions"
        )
    t = r.get("training")
    if t:
        print(f"\nTraining (bench_prism_pipeline.py, {t['date']}, {t['device']})")
        print(
            f"  full step {t['samples_per_s_full_step']} / model alone "
            f"{t['samples_per_s_model_alone']} samples/s = {t['ratio']} "
            f"(median of pairs {t['ratio_median_of_pairs']}); target >= {TARGETS['train_pipeline']}"
        )
    m = r.get("memory")
    rows = []
    if c:
        rows += [
            ("collection, 1 worker (the worker is the process)", c["1_workers"]["self_MiB"]),
            ("collection, 2 workers: largest worker", c["2_workers"]["largest_child_MiB"]),
        ]
    if m:
        rows += [
            ("training at quick scale: trainer process", m["self_MiB"]),
            ("training at quick scale: largest DataLoader worker", m["largest_child_MiB"]),
        ]
    if rows:
        print("\nMemory, peak RSS [MiB]")
        for label, value in rows:
            print(f"  {label:<52} {value:8.0f}")


def main() -> None:
    if len(sys.argv) > 2 and sys.argv[1] == "--child":
        print(json.dumps(CHILDREN[sys.argv[2]](**json.loads(sys.argv[3]))))
        return
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--episodes", type=int, default=32, help="successes per collection run")
    parser.add_argument("--repeats", type=int, default=1, help="alternated collection runs")
    parser.add_argument("--image-size", type=int, default=150)
    parser.add_argument("--eval-episodes", type=int, default=8)
    parser.add_argument("--eval-envs", type=int, default=8, help="envs stepped together")
    parser.add_argument("--eval-repeats", type=int, default=3, help="alternated evaluation rounds")
    parser.add_argument(
        "--precisions",
        nargs="+",
        default=["float32", "bfloat16"],
        choices=["float32", "bfloat16"],
        help="evaluator precisions to measure (prism.Policy)",
    )
    parser.add_argument(
        "--only", choices=["collection", "evaluation", "memory"], help="run one stage alone"
    )
    parser.add_argument("--policy", default=None, help="a PRISM run or checkpoint to evaluate")
    parser.add_argument("--train-steps", type=int, default=30, help="steps of the memory run")
    parser.add_argument("--train", action="store_true", help="run bench_prism_pipeline.py first")
    parser.add_argument("--json", type=Path, default=ROOT / "results" / "bench_pipeline.json")
    args = parser.parse_args()
    t0 = time.perf_counter()
    result: dict[str, Any] = {
        "date": time.strftime("%Y-%m-%d %H:%M"),
        "machine": f"{platform.machine()}, {os.cpu_count()} CPUs, load {os.getloadavg()[0]:.1f}",
        "args": {k: str(v) for k, v in vars(args).items()},
    }
    with tempfile.TemporaryDirectory(prefix="bench-pipeline-") as tmp:
        root = Path(tmp)
        if args.only in (None, "collection"):
            result["collection"] = bench_collection(
                root, args.episodes, args.image_size, args.repeats
            )
        if args.only in (None, "evaluation"):
            policy = args.policy or tiny_policy(root, args.image_size)
            result["evaluation"] = run_child(
                "eval",
                policy=policy,
                episodes=args.eval_episodes,
                image_size=args.image_size,
                envs=args.eval_envs,
                repeats=args.eval_repeats,
                precisions=args.precisions,
            )
        if args.only in (None, "memory"):
            result["memory"] = bench_memory_training(root, args.train_steps)
    result["training"] = training_figures(args.train)
    result["load_after"] = round(os.getloadavg()[0], 1)
    result["wall_s"] = time.perf_counter() - t0
    print_report(result)
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(result, indent=1) + "\n")
    print(f"\nbench_pipeline: {result['wall_s']:.0f} s; figures in {args.json}")


if __name__ == "__main__":
    main()
