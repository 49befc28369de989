"""Throughput of the warp backend against the C backend on the same machine; expert parity.

    python bench/bench_warp.py --device cpu --worlds 8 16 --image-sizes 64     # this CPU
    python bench/bench_warp.py --device cuda:0 --worlds 256 1024 4096 --image-sizes 64 150
    python bench/bench_warp.py --parity --device cpu --episodes 16             # experts, both

Prints and writes JSON (``--out``): per (worlds, image size) the batched env's steps/s with
random actions on random designs, and the shares of one step spent in the device physics, the
device render, and the host (IK, shadows, success rules, privileged state); the reset's cost per
world; the C backend (``MorphEnv``) with one process per CPU core, side by side; and with
``--collect`` the warp collection's demonstrations per minute on reach and pick. ``--parity``
runs every task's scripted expert on both backends on the same seeds (the human design and
random designs) and prints the success rates side by side.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import tempfile
import time
from pathlib import Path

import numpy as np

import morphgym
from morphgym.warp import BatchedMorphEnv
from morphgym.warp._import import mjw, wp


def _random_actions(env: BatchedMorphEnv, rng: np.random.Generator) -> np.ndarray:
    """Small random displacements, no turn, random fingers: the C workers' actions too."""
    n = env.num_envs
    return np.concatenate(
        [
            rng.uniform(-0.02, 0.02, (n, 3)),
            np.tile([1.0, 0, 0, 0], (n, 1)),
            rng.uniform(0, 1, (n, 1)),
        ],
        axis=1,
    ).astype(np.float32)


def bench_warp(task: str, worlds: int, size: int, device: str | None, steps: int) -> dict:
    env = BatchedMorphEnv(task, worlds, morph="random", image_size=size, device=device)
    t = time.perf_counter()
    env.reset(seed=0)
    reset_s = time.perf_counter() - t
    rng = np.random.default_rng(0)
    env.step(_random_actions(env, rng))  # compiles what the reset did not
    wp.synchronize()
    t = time.perf_counter()
    for _ in range(steps):
        env.step(_random_actions(env, rng))
    wp.synchronize()
    step_s = (time.perf_counter() - t) / steps
    with wp.ScopedDevice(device):  # the device physics alone: one env step's substeps
        t = time.perf_counter()
        for _ in range(3):
            for _ in range(morphgym.constants.N_SUBSTEPS):
                mjw.step(env.batch.model, env.data)
            mjw.forward(env.batch.model, env.data)
        wp.synchronize()
        physics_s = (time.perf_counter() - t) / 3
        t = time.perf_counter()
        for _ in range(3):
            env.render_onboard()
        render_s = (time.perf_counter() - t) / 3
    env.close()
    return {
        "task": task,
        "worlds": worlds,
        "image_size": size,
        "env_steps_per_s": worlds / step_s,
        "step_ms": 1e3 * step_s,
        "physics_share": physics_s / step_s,
        "render_share": render_s / step_s,
        "host_share": max(0.0, 1.0 - (physics_s + render_s) / step_s),
        "reset_ms_per_world": 1e3 * reset_s / worlds,
    }


def _c_worker(args: tuple[str, int, int, int]) -> tuple[int, float]:
    import gymnasium as gym

    task, size, steps, seed = args
    env = gym.make(morphgym.ENV_IDS[task], morph="random", image_size=size)
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    t = time.perf_counter()
    for _ in range(steps):
        action = np.concatenate([rng.uniform(-0.02, 0.02, 3), [1, 0, 0, 0], rng.uniform(0, 1, 1)])
        _, _, term, trunc, _ = env.step(action)
        if term or trunc:
            env.reset()
    return steps, time.perf_counter() - t


def bench_c(task: str, size: int, steps: int, processes: int) -> dict:
    """The C backend with ``processes`` processes stepping at once (one per core)."""
    with mp.get_context("spawn").Pool(processes) as pool:
        results = pool.map(_c_worker, [(task, size, steps, i) for i in range(processes)])
    rate = sum(n / s for n, s in results)
    return {"task": task, "image_size": size, "processes": processes, "env_steps_per_s": rate}


def parity(device: str | None, episodes: int, tasks: list[str]) -> list[dict]:
    """Every task's expert on both backends, the same seeds: human and random designs."""
    import gymnasium as gym

    from morphgym import make_expert

    rows = []
    for task in tasks:
        for morph in (None, "random"):
            env = BatchedMorphEnv(task, episodes, morph=morph, image_size=16, device=device,
                                  autoreset=False)  # fmt: skip
            env.reset(seed=1000)
            experts = [make_expert(h) for h in env.hosts]
            for x in experts:
                x.reset()
            done = np.zeros(episodes, dtype=bool)
            success = np.zeros(episodes, dtype=bool)
            hold = np.array([0, 0, 0, 1, 0, 0, 0, 1], dtype=np.float32)
            while not done.all():
                actions = np.stack([x.act() if not d else hold for x, d in zip(experts, done)])
                _, _, term, trunc, _ = env.step(actions)
                success |= term
                done |= term | trunc
            env.close()
            c_success = []
            for i in range(episodes):
                c = gym.make(morphgym.ENV_IDS[task], morph=morph, image_size=16)
                expert = make_expert(c)
                obs, info = c.reset(seed=1000 + i)
                expert.reset(obs, info)
                while True:
                    obs, _, term, trunc, _ = c.step(expert.act(obs))
                    if term or trunc:
                        c_success.append(bool(term))
                        break
                c.close()
            row = {
                "task": task,
                "design": "human" if morph is None else "random",
                "episodes": episodes,
                "warp_success": float(success.mean()),
                "c_success": float(np.mean(c_success)),
                "both": int((success & np.array(c_success)).sum()),
            }
            print(json.dumps(row))
            rows.append(row)
    return rows


def collect_rate(task: str, worlds: int, device: str | None, size: int) -> dict:
    from morphgym.collect import CollectConfig, collect

    with tempfile.TemporaryDirectory() as tmp:
        cfg = CollectConfig(task=task, episodes=worlds // 2, backend="warp", device=device,
                            unit_size=worlds, image_size=size, out=Path(tmp) / "d")  # fmt: skip
        summary = collect(cfg)
    return {"task": task, "worlds": worlds, "image_size": size,
            "demos_per_min": summary["successes_per_min"], "wall_s": summary["wall_s"]}  # fmt: skip


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--device", default=None)
    p.add_argument("--task", default="reach")
    p.add_argument("--worlds", type=int, nargs="+", default=[8, 16])
    p.add_argument("--image-sizes", type=int, nargs="+", default=[64])
    p.add_argument("--steps", type=int, default=5)
    p.add_argument("--c-steps", type=int, default=100)
    p.add_argument("--processes", type=int, default=os.cpu_count() or 1)
    p.add_argument("--collect", type=int, default=0, help="worlds of a collection batch (0: none)")
    p.add_argument("--parity", action="store_true")
    p.add_argument("--episodes", type=int, default=16)
    p.add_argument("--budget-s", type=float, default=1e9, help="skip what starts after this")
    p.add_argument("--out", type=Path, default=None)
    a = p.parse_args()
    t0 = time.perf_counter()
    report: dict = {"device": a.device or str(wp.get_device()), "date": time.strftime("%Y-%m-%d")}
    if a.parity:
        report["parity"] = parity(a.device, a.episodes, list(morphgym.TASKS))
    else:
        report["warp"], report["c"] = [], []
        for size in a.image_sizes:
            report["c"].append(bench_c(a.task, size, a.c_steps, a.processes))
            print(json.dumps(report["c"][-1]))
            for n in a.worlds:
                if time.perf_counter() - t0 > a.budget_s:
                    report["warp"].append({"worlds": n, "image_size": size, "skipped": "time"})
                    continue
                report["warp"].append(bench_warp(a.task, n, size, a.device, a.steps))
                ratio = report["warp"][-1]["env_steps_per_s"] / report["c"][-1]["env_steps_per_s"]
                report["warp"][-1]["ratio_to_c_all_cores"] = ratio
                print(json.dumps(report["warp"][-1]))
        if a.collect:
            report["collect"] = [
                collect_rate(t, a.collect, a.device, 64)
                for t in ("reach", "pick")
                if time.perf_counter() - t0 < a.budget_s
            ]
            print(json.dumps(report["collect"]))
    if a.out:
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
