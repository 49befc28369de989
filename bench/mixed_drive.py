"""Which half of π_R fails on reach: its translation or its rotation?

Rolls out a PRISM policy's onboard branch on held-out reach episodes three ways: π_R alone, π_R's
translation with the scripted expert's rotation, and the expert's translation with π_R's rotation
(the finger command is π_R's in all three). docs/notebook/onboard-reach.md ("What makes π_R see")
quotes it.

    python bench/mixed_drive.py --policy runs/onboard_reach/quick/perturb-32-long-s0 --episodes 32

Prints one line per drive: successes, median final distance [mm] and angle [°], median smallest
distance [mm]; ``--json`` keeps them.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import gymnasium as gym
import numpy as np

import morphgym
from optimize.evaluate import HELD_OUT_SEED
from prism import ChunkFollower, load_policy

DRIVES = ("pi_R", "pi_R xyz + expert rotation", "expert xyz + pi_R rotation")


def rollout(env: gym.Env, expert, policy, seed: int, drive: str) -> dict[str, float]:
    """One episode of ``drive``; its success, final and smallest distance and final angle."""
    obs, info = env.reset(seed=seed)
    expert.reset(obs, info)
    follower = ChunkFollower(policy, 1)  # as the evaluator acts (a chunked head's ensemble)
    smallest = np.inf
    while True:
        label = expert.act(obs)
        action = np.asarray(follower.act(obs, 0, mode="onboard"), dtype=np.float32).copy()
        if policy.rotation_action == "target":
            action = env.unwrapped.delta_action(action)
        if drive == DRIVES[1]:
            action[3:7] = label[3:7]
        elif drive == DRIVES[2]:
            action[:3] = label[:3]
        obs, _, terminated, truncated, info = env.step(action)
        smallest = min(smallest, info["terms"].get("goal_distance", np.inf))
        if terminated or truncated:
            break
    terms = info["terms"]
    return {
        "success": float(info["is_success"]),
        "final_mm": 1000 * terms.get("goal_distance", np.nan),
        "final_deg": float(np.degrees(terms.get("goal_angle", np.nan))),
        "smallest_mm": 1000 * float(smallest),
    }


def main(argv: list[str] | None = None) -> dict[str, dict[str, float]]:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--policy", type=Path, required=True, help="PRISM run folder or checkpoint")
    p.add_argument("--episodes", type=int, default=32)
    p.add_argument("--seed", type=int, default=HELD_OUT_SEED, help="first episode seed")
    p.add_argument("--json", type=Path, default=None)
    a = p.parse_args(argv)
    policy = load_policy(a.policy)
    env = gym.make("MorphReach-v0", morph=None, image_size=policy.stats.image_size)
    expert = morphgym.make_expert(env)
    out = {}
    for drive in DRIVES:
        rows = [rollout(env, expert, policy, a.seed + k, drive) for k in range(a.episodes)]
        med = {k: float(np.median([r[k] for r in rows])) for k in rows[0] if k != "success"}
        out[drive] = {"successes": sum(r["success"] for r in rows), "episodes": a.episodes, **med}
        print(
            f"{drive:<28} {int(out[drive]['successes'])}/{a.episodes}  final {med['final_mm']:.0f} mm"
            f" {med['final_deg']:.1f}°  smallest {med['smallest_mm']:.0f} mm",
            flush=True,
        )
    env.close()
    if a.json:
        a.json.write_text(json.dumps(out, indent=1))
    return out


if __name__ == "__main__":
    main()
