"""Onboard renders per second with llvmpipe's rasteriser threads on (one per CPU, Mesa's default)
and off (``LP_NUM_THREADS=0``, what ``import morphgym`` sets unless the user chose).

Each arm runs in a fresh process (Mesa reads the variable when it loads), the arms alternate
``--repeats`` times, and the ratio is of the medians measured in this one run:

    python bench/bench_lp_threads.py [--frames 300] [--repeats 3] [--image-size 150]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys

_CHILD = """
import json, sys, time
import gymnasium as gym
import morphgym

frames, size = int(sys.argv[1]), int(sys.argv[2])
env = gym.make("MorphReach-v0", image_size=size)
env.reset(seed=0)
u = env.unwrapped
u.observe()  # the first render sets GL up: not timed
t0 = time.perf_counter()
for _ in range(frames):
    u.observe()
print(json.dumps({"fps": frames / (time.perf_counter() - t0)}))
"""


def _fps(threads: str, frames: int, size: int) -> float:
    env = {**os.environ, "LP_NUM_THREADS": threads}
    out = subprocess.run(
        [sys.executable, "-c", _CHILD, str(frames), str(size)],
        env=env,
        capture_output=True,
        text=True,
        check=True,
    )
    return float(json.loads(out.stdout.strip().splitlines()[-1])["fps"])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--frames", type=int, default=300)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--image-size", type=int, default=150)
    args = parser.parse_args()
    arms = {"threads on": str(os.cpu_count() or 1), "LP_NUM_THREADS=0": "0"}
    fps: dict[str, list[float]] = {name: [] for name in arms}
    for _ in range(args.repeats):
        for name, threads in arms.items():
            fps[name].append(_fps(threads, args.frames, args.image_size))
    print(
        f"onboard renders/s at {args.image_size}², {args.frames} frames, {args.repeats} runs each"
    )
    for name, values in fps.items():
        print(f"  {name:<18} median {statistics.median(values):7.0f}   runs {values}")
    on, off = (statistics.median(v) for v in fps.values())
    print(f"  ratio off/on: {off / on:.2f}")


if __name__ == "__main__":
    main()
