"""Renders the pictures of docs/robot.md and the README: the human, all-min and all-max designs.

Each design is shown at the start of a pick episode (seed 0) from the external camera ``overview`` and
from the robot's own ``onboard`` camera. Run: ``python examples/robot_figures.py [--out docs/images]``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import gymnasium as gym
import imageio.v2 as imageio
import numpy as np

import morphgym

DESIGNS = {
    "human": morphgym.Morphology.human(),
    "min": morphgym.Morphology.minimum(),
    "max": morphgym.Morphology.maximum(),
}


def render(morph: morphgym.Morphology, task: str = "pick") -> tuple[np.ndarray, np.ndarray]:
    env = gym.make(morphgym.ENV_IDS[task], morph=morph, image_size=240, render_mode="rgb_array")
    obs, _ = env.reset(seed=0)
    overview = env.render()
    env.close()
    return overview, obs["image"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--out", type=Path, default=Path("docs/images"))
    out = parser.parse_args().out
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for name, morph in DESIGNS.items():
        overview, onboard = render(morph)
        imageio.imwrite(out / f"robot_{name}_overview.png", overview)
        imageio.imwrite(out / f"robot_{name}_onboard.png", onboard)
        pad = np.full((overview.shape[0], onboard.shape[1], 3), 255, np.uint8)
        top = (overview.shape[0] - onboard.shape[0]) // 2
        pad[top : top + onboard.shape[0]] = onboard
        rows.append(np.concatenate([overview, pad], axis=1))
    imageio.imwrite(out / "robot.png", np.concatenate(rows[:1], axis=0))
    imageio.imwrite(out / "designs.png", np.concatenate(rows, axis=0)[::2, ::2])
    print(f"wrote figures to {out}")


if __name__ == "__main__":
    main()
