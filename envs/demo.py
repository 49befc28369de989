"""``magic demo``: renders the human design and random designs from both cameras and runs every task.

Each env is stepped by its scripted expert. Writes, under the output folder: ``designs.png`` (overview
and onboard view of each design at the reset of each task), one ``<design>.mp4`` per design (overview |
onboard, side by side, every task in turn) and ``summary.json`` (design, lengths, expert success).
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path
from typing import Annotated, Any

import gymnasium as gym
import imageio.v2 as imageio
import numpy as np
import tyro
from tqdm import tqdm

from morphgym import constants as C
from morphgym.episode import EpisodeResult, rollout
from morphgym.experts import make_expert
from morphgym.morphology import Morphology
from morphgym.registration import ENV_IDS
from morphgym.rendering import side_by_side


@dataclasses.dataclass(frozen=True)
class DemoConfig:
    """Render designs and step every env."""

    out: Annotated[Path, tyro.conf.arg(help="output folder")] = Path("runs/demo")
    random_designs: Annotated[int, tyro.conf.arg(help="random designs besides the human one")] = 2
    steps: Annotated[int, tyro.conf.arg(help="most env steps per task in each video")] = 200
    image_size: Annotated[int, tyro.conf.arg(help="onboard image side [px]")] = 150
    seed: Annotated[int, tyro.conf.arg(help="seed of the designs and the episodes")] = 0

    def __post_init__(self) -> None:
        if self.random_designs < 0 or self.steps < 1:
            raise ValueError(
                f"random_designs must be >= 0 and steps >= 1, got {self.random_designs}, {self.steps}"
            )


def _episode(
    env: gym.Env, cfg: DemoConfig, row: list[np.ndarray], frames: list[np.ndarray]
) -> EpisodeResult:
    """The expert's episode of ``env``: the reset's half-size overview | onboard tile onto
    ``row``, and an overview | onboard frame a step onto ``frames``."""
    expert = make_expert(env)

    def tile(obs: dict[str, Any], info: dict[str, Any]) -> None:
        overview = env.render()
        assert isinstance(overview, np.ndarray)  # render_mode="rgb_array"
        row.append(side_by_side(overview[::2, ::2], obs["image"]))

    def frame(obs: dict[str, Any], action: np.ndarray, reward: float, info: dict[str, Any]) -> None:
        overview = env.render()
        assert isinstance(overview, np.ndarray)
        frames.append(side_by_side(overview, obs["image"]))

    return rollout(
        env, expert.act, cfg.seed, expert=expert, on_reset=tile, on_step=frame, max_steps=cfg.steps
    )


def run_demo(cfg: DemoConfig) -> Path:
    """Runs the demo and returns the output folder."""
    cfg.out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(cfg.seed)
    designs = {"human": Morphology.human()}
    designs.update({f"random{i}": Morphology.sample(rng) for i in range(cfg.random_designs)})
    tiles, summary = [], {}
    bar = tqdm(total=len(designs) * len(ENV_IDS), desc="demo", unit="episode")
    t0 = time.perf_counter()
    steps = 0
    for name, morph in designs.items():
        frames: list[np.ndarray] = []
        row: list[np.ndarray] = []
        outcome = {}
        for task, env_id in ENV_IDS.items():
            env = gym.make(env_id, morph=morph, image_size=cfg.image_size, render_mode="rgb_array")
            result = _episode(env, cfg, row, frames)
            steps += result.steps
            outcome[task] = result.success
            bar.update()
            bar.set_postfix(steps_per_s=f"{steps / (time.perf_counter() - t0):.0f}")
            env.close()
        tiles.append(np.concatenate(row, axis=1))
        video = cfg.out / f"{name}.mp4"
        # imageio's stub wants List[ArrayLike] (invariant); its docs take any sequence of arrays.
        imageio.mimwrite(video, frames, fps=int(C.CONTROL_HZ), macro_block_size=1)  # type: ignore[arg-type]
        summary[name] = {
            "morph": morph.to_dict(),
            "lengths": morph.lengths(),
            "expert_success": outcome,
            "video": video.name,
        }
        print(f"demo: {name}: expert success {outcome}")
    bar.close()
    imageio.imwrite(cfg.out / "designs.png", np.concatenate(tiles, axis=0))
    wall = time.perf_counter() - t0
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
