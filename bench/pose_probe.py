"""How well can an image encoder read the hand's pose from one onboard frame, on new episodes?

The question under π_R's reach failure (docs/notebook/onboard-reach.md, "What makes π_R see"): the
onboard policy must know where its hand is, to ~1 cm and a few degrees, from a 64² frame. This probe
trains encoder R's CNN (``model.image_encoder``, the same layers as `prism.model`) plus an MLP that
also reads the design, to regress the hand's pose (``privileged/ee``: position and quaternion) by
MSE, for a fixed wall time, and reports on the training frames and on a held-out dataset:

- the position error per axis [mm] (median of |error| and RMSE) and the 90th percentile of the 3-D
  error;
- the orientation error [°] on frames whose hand is > 10° from the mean orientation (the frames
  where the gripper must turn), beside a constant prediction's error on them.

    python bench/pose_probe.py --train runs/onboard_reach/quick/data --val runs/data/reach_val
    python bench/pose_probe.py --train DATA DATA-perturbed… --val VAL   # + magic perturb frames

No policy, no alignment, no actions: it isolates the encoder's localisation from BC. Prints one
line per setting; ``--json`` keeps the figures.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import h5py
import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from morphgym.dataset import shard_paths
from prism.model import ImageEncoder


def load(folders: list[Path]) -> dict[str, np.ndarray]:
    """Every frame's image, design and hand pose (quaternion sign fixed to w ≥ 0)."""
    parts: dict[str, list[np.ndarray]] = {"image": [], "morph": [], "ee": []}
    for folder in folders:
        for path in shard_paths(folder):
            with h5py.File(path, "r") as f:
                for name in f["data"]:
                    g = f["data"][name]
                    parts["image"].append(g["obs/image"][:])
                    parts["morph"].append(g["obs/morph"][:])
                    parts["ee"].append(g["obs/privileged/ee"][:, :7])
    if not parts["ee"]:
        raise SystemExit(f"pose_probe: no episodes in {[str(f) for f in folders]}")
    out = {k: np.concatenate(v) for k, v in parts.items()}
    out["ee"][:, 3:] *= np.where(out["ee"][:, 3:4] < 0, -1.0, 1.0)
    return out


class PoseNet(nn.Module):
    """Encoder R's CNN and image layer, then an MLP over (features, design) to the pose (7)."""

    def __init__(self, cnn: str, hidden: int = 256) -> None:
        super().__init__()
        encoder = ImageEncoder(cnn, hidden, 64)  # type: ignore[arg-type]
        self.cnn, self.image_fc = encoder.cnn, encoder.image_fc
        self.head = nn.Sequential(
            nn.Linear(hidden + 7, hidden), nn.ReLU(), nn.Linear(hidden, 7)
        )  # fmt: skip

    def forward(self, image: torch.Tensor, morph: torch.Tensor) -> torch.Tensor:
        return self.head(torch.cat([self.image_fc(self.cnn(image - 0.5)), morph], dim=-1))


def errors(pred: np.ndarray, true: np.ndarray, mean_quat: np.ndarray) -> dict[str, object]:
    """Position error per axis [mm] and orientation error on turned frames [°]."""
    err = (pred[:, :3] - true[:, :3]) * 1000
    quat = pred[:, 3:] / np.linalg.norm(pred[:, 3:], axis=1, keepdims=True)

    def angle(q: np.ndarray) -> np.ndarray:
        dot = np.abs((q * true[:, 3:]).sum(axis=1))
        return np.degrees(2 * np.arccos(np.clip(dot, 0.0, 1.0)))

    const = angle(np.broadcast_to(mean_quat, quat.shape))
    turned = const > 10.0
    return {
        "pos_median_mm": [round(float(x), 1) for x in np.median(np.abs(err), axis=0)],
        "pos_rmse_mm": [round(float(x), 1) for x in np.sqrt((err**2).mean(axis=0))],
        "pos_p90_mm": round(float(np.percentile(np.linalg.norm(err, axis=1), 90)), 1),
        "turned_frames": int(turned.sum()),
        "angle_turned_deg": round(float(angle(quat)[turned].mean()), 1) if turned.any() else None,
        "angle_turned_const_deg": round(float(const[turned].mean()), 1) if turned.any() else None,
    }


def main(argv: list[str] | None = None) -> dict[str, object]:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--train", type=Path, nargs="+", required=True, help="dataset folder(s)")
    p.add_argument("--val", type=Path, required=True, help="held-out dataset folder")
    p.add_argument("--cnn", default="small", choices=["small", "wide", "keypoint"])
    p.add_argument("--seconds", type=float, default=300.0, help="training wall time")
    p.add_argument("--batch", type=int, default=64)
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--eval-frames", type=int, default=3000, help="frames scored per set")
    p.add_argument("--json", type=Path, default=None)
    a = p.parse_args(argv)
    torch.manual_seed(a.seed)
    rng = np.random.default_rng(a.seed)
    train, val = load(a.train), load([a.val])
    mu, sd = train["ee"].mean(0), train["ee"].std(0) + 1e-6
    m_mu, m_sd = train["morph"].mean(0), train["morph"].std(0) + 1e-6
    mean_quat = mu[3:] / np.linalg.norm(mu[3:])
    net = PoseNet(a.cnn)
    opt = torch.optim.Adam(net.parameters(), lr=a.lr)
    target = torch.from_numpy((train["ee"] - mu) / sd).float()

    def inputs(d: dict[str, np.ndarray], idx: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        image = torch.from_numpy(d["image"][idx]).permute(0, 3, 1, 2).float() / 255
        return image, torch.from_numpy((d["morph"][idx] - m_mu) / m_sd).float()

    def score(d: dict[str, np.ndarray]) -> dict[str, object]:
        n = len(d["ee"])
        idx = np.sort(rng.choice(n, min(n, a.eval_frames), replace=False))
        net.eval()
        with torch.no_grad():
            pred = np.concatenate(
                [net(*inputs(d, idx[i : i + 500])).numpy() for i in range(0, len(idx), 500)]
            )
        net.train()
        return errors(pred * sd + mu, d["ee"][idx], mean_quat)

    steps, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < a.seconds:
        idx = rng.integers(0, len(target), a.batch)
        loss = F.mse_loss(net(*inputs(train, idx)), target[idx])
        opt.zero_grad()
        loss.backward()
        opt.step()
        steps += 1
    result = {
        "train": [str(f) for f in a.train],
        "val": str(a.val),
        "cnn": a.cnn,
        "frames": len(target),
        "steps": steps,
        "seconds": a.seconds,
        "on_train": score(train),
        "held_out": score(val),
    }
    print(json.dumps(result))
    if a.json:
        a.json.parent.mkdir(parents=True, exist_ok=True)
        a.json.write_text(json.dumps(result, indent=1))
    return result


if __name__ == "__main__":
    main()
