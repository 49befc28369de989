"""``magic demo``: renders the human design and random designs from both cameras and steps every env.

Writes, under the output folder: ``designs.png`` (onboard and overview view of each design at the reset
of each task), one ``<design>.mp4`` per design (overview | onboard, side by side, every task in turn)
and ``summary.json``.
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path
from typing import Annotated

import gymnasium as gym
import imageio.v2 as imageio
import numpy as np
import tyro
from tqdm import tqdm

from morphgym.morphology import Morphology
from morphgym.registration import ENV_IDS


@dataclasses.dataclass(frozen=True)
class DemoConfig:
    """Render designs and step every env."""

    out: Annotated[Path, tyro.conf.arg(help="output folder")] = Path("runs/demo")
    random_designs: Annotated[int, tyro.conf.arg(help="random designs besides the human one")] = 2
    steps: Annotated[int, tyro.conf.arg(help="env steps per task in each video")] = 60
    image_size: Annotated[int, tyro.conf.arg(help="onboard image side [px]")] = 150
    seed: Annotated[int, tyro.conf.arg(help="seed of the designs and the episodes")] = 0

    def __post_init__(self) -> None:
        if self.random_designs < 0 or self.steps < 1:
            raise ValueError(
                f"random_designs must be >= 0 and steps >= 1, got {self.random_designs}, {self.steps}"
            )


def _smooth_random_actions(rng: np.random.Generator, n: int) -> np.ndarray:
    """Random ee motions that wander smoothly (white noise would only jitter in place)."""
    actions = np.zeros((n, 8), dtype=np.float32)
    vel = np.zeros(3)
    for t in range(n):
        vel = 0.85 * vel + 0.15 * rng.uniform(-0.04, 0.04, size=3)
        actions[t, :3] = vel
        actions[t, 3] = 1.0
        actions[t, 4:7] = rng.normal(0.0, 0.03, size=3)
        actions[t, 7] = 1.0 if (t // 20) % 2 == 0 else 0.0
    return actions


def _side_by_side(overview: np.ndarray, onboard: np.ndarray) -> np.ndarray:
    h = overview.shape[0]
    reps = max(1, h // onboard.shape[0])
    big = np.kron(onboard, np.ones((reps, reps, 1), dtype=np.uint8))
    pad = np.zeros((h, big.shape[1], 3), dtype=np.uint8)
    pad[: big.shape[0]] = big[:h]
    return np.concatenate([overview, pad], axis=1)


def run_demo(cfg: DemoConfig) -> Path:
    """Runs the demo and returns the output folder."""
    cfg.out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(cfg.seed)
    designs = {"human": Morphology.human()}
    designs.update({f"random{i}": Morphology.sample(rng) for i in range(cfg.random_designs)})
    tiles, summary = [], {}
    bar = tqdm(total=len(designs) * len(ENV_IDS) * cfg.steps, desc="demo", unit="step")
    t0 = time.perf_counter()
    for name, morph in designs.items():
        frames, row = [], []
        for env_id in ENV_IDS.values():
            env = gym.make(env_id, morph=morph, image_size=cfg.image_size, render_mode="rgb_array")
            obs, _ = env.reset(seed=cfg.seed)
            overview = env.render()
            row.append(_side_by_side(overview[::2, ::2], obs["image"]))
            for action in _smooth_random_actions(rng, cfg.steps):
                obs, _, terminated, truncated, _ = env.step(action)
                frames.append(_side_by_side(env.render(), obs["image"]))
                bar.update()
                if terminated or truncated:
                    break
            env.close()
        tiles.append(np.concatenate(row, axis=1))
        video = cfg.out / f"{name}.mp4"
        imageio.mimwrite(video, frames, fps=20, macro_block_size=1)
        summary[name] = {"morph": morph.to_dict(), "lengths": morph.lengths(), "video": video.name}
    bar.close()
    imageio.imwrite(cfg.out / "designs.png", np.concatenate(tiles, axis=0))
    wall = time.perf_counter() - t0
    steps = len(designs) * len(ENV_IDS) * cfg.steps
    summary["_run"] = {"wall_s": wall, "steps_per_s": steps / wall}
    (cfg.out / "summary.json").write_text(json.dumps(summary, indent=2))
    print(
        f"demo: {steps} steps in {wall:.1f} s ({steps / wall:.0f} steps/s incl. overview renders)"
    )
    print(f"demo: wrote designs.png, {len(designs)} videos and summary.json to {cfg.out.resolve()}")
    return cfg.out


def main(argv: list[str] | None = None) -> int:
    cfg = tyro.cli(DemoConfig, args=argv, prog="magic demo")
    run_demo(cfg)
    return 0
