"""Offline probe of π_R: its action and state-head error on held-out expert frames.

Closed-loop success is the measure (examples/exp_onboard_reach.py); this says *what* encoder R gets
wrong on frames of the expert's own path: the xyz error and the cosine of π_R's and π_P's action
with the expert's on the moving frames, and, for a run with a state head, its standardised error
per privileged entry on held-out and on training frames (docs/notebook/onboard-reach.md, "What makes
π_R see").

    magic collect --task reach --episodes 100 --morph random --workers 2 --image-size 64 \\
        --seed 1000000 --out runs/data/reach_val
    python bench/onboard_probe.py --val runs/data/reach_val --train runs/onboard_reach/quick/data \\
        runs/onboard_reach/quick/paper-s0 runs/onboard_reach/quick/state-ee-s0
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from prism import PrismDataset, load_policy
from prism.data import hold_frames


def probe(run: Path, val: PrismDataset, train: PrismDataset, train_frames: int) -> None:
    model = load_policy(run).model
    picks = {
        "held-out": (val, np.arange(len(val))),
        "training": (train, np.sort(np.random.default_rng(0).choice(len(train), train_frames))),
    }
    for name, (dataset, index) in picks.items():
        batch = dataset[np.unique(index)]
        actions = batch["action"]
        moving = ~hold_frames(actions)
        with torch.no_grad():
            inputs = model.prepare({k: torch.as_tensor(v) for k, v in batch.items()})
            z_m = model.encode_morph(inputs)
            z_r, z_p = model.encode_onboard(inputs), model.encode_privileged(inputs)
            parts = []
            for branch, z in (("π_R", z_r), ("π_P", z_p)):
                a = model.to_env_action(model.policy(z, z_m)).numpy()
                err = np.linalg.norm(a[:, :3] - actions[:, :3], axis=1) * 1000  # [mm]
                norms = np.linalg.norm(a[:, :3], axis=1) * np.linalg.norm(actions[:, :3], axis=1)
                cos = (a[:, :3] * actions[:, :3]).sum(1) / (norms + 1e-9)
                parts.append(
                    f"{branch} xyz error {err.mean():.1f} mm (moving {err[moving].mean():.1f}), "
                    f"cosine on moving frames {cos[moving].mean():.2f}"
                )
            zero = np.linalg.norm(actions[:, :3], axis=1).mean() * 1000
            print(f"{run} {name}: {'; '.join(parts)}; zero action {zero:.1f} mm")
            if model.state_head is not None:
                state = model.predict_state(z_r, z_m) - model.state_target(inputs)
                mse = state.square().mean(0).numpy()
                print(f"{run} {name}: state head MSE per entry {' '.join(f'{m:.3f}' for m in mse)}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path, help="PRISM run folders")
    parser.add_argument("--val", type=Path, required=True, help="held-out expert dataset")
    parser.add_argument("--train", type=Path, required=True, help="the runs' training dataset")
    parser.add_argument("--train-frames", type=int, default=3000)
    args = parser.parse_args()
    val = PrismDataset(args.val, cache_images=True)
    train = PrismDataset(args.train)
    for run in args.runs:
        probe(run, val, train, args.train_frames)


if __name__ == "__main__":
    main()
