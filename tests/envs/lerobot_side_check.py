"""Run by `.venv-lerobot/bin/python` (the side environment of `make check-lerobot`), never by pytest
in the project's environment: lerobot 0.4.4's own `LeRobotDataset` loads a morphgym LeRobot export
and a few ACT training steps run on it, as `lerobot-train --policy.type=act` does them.

    lerobot_side_check.py EXPORT_DIR EXPECTED_NPZ

EXPECTED_NPZ holds what the HDF5 source says (written by tests/envs/test_export_lerobot_loader.py,
which reads the shards with h5py): `images` (N, H, W, 3) uint8, `actions` (N, 8), `state`,
`environment_state` and `episode_ends` (each episode's end frame, exclusive). This script
imports no morphgym (the side environment has none): it prints one JSON line of what it found, and
the test asserts on it.
"""

import json
import sys
import time
from pathlib import Path
from typing import Any

import lerobot
import numpy as np
import torch
from lerobot.configs.types import FeatureType
from lerobot.datasets.factory import resolve_delta_timestamps
from lerobot.datasets.lerobot_dataset import LeRobotDataset, LeRobotDatasetMetadata
from lerobot.datasets.utils import dataset_to_policy_features
from lerobot.policies.act.configuration_act import ACTConfig
from lerobot.policies.act.modeling_act import ACTPolicy
from lerobot.policies.factory import make_pre_post_processors

IMAGE = "observation.images.onboard"
CHUNK = 10  # ACT's action chunk, short: a reach episode here is a few dozen steps
STEPS = 3
BATCH = 4


def check_frames(dataset: LeRobotDataset, expected: Any) -> dict[str, Any]:
    """Compare every frame lerobot returns with the HDF5 source: counts of mismatching frames (0 is
    exact equality) for the image, the current action, the whole action chunk with its padding
    flags, and the two state vectors; and the task strings seen."""
    images, actions = expected["images"], expected["actions"]
    ends = [int(e) for e in expected["episode_ends"]]
    mismatches = {"image": 0, "action": 0, "action_chunk": 0, "action_is_pad": 0, "state": 0}
    tasks: set[object] = set()  # what lerobot hands as the task: each should be the string
    episode = 0
    for i in range(len(dataset)):
        item = dataset[i]
        if i == ends[episode]:
            episode += 1
        end = ends[episode]
        # lerobot hands images as float32 (C, H, W) in [0, 1] (torchvision's ToTensor: uint8 / 255);
        # k / 255 in float32 times 255 rounds back to k, so the uint8 comparison is exact.
        image = (item[IMAGE] * 255).round().to(torch.uint8).permute(1, 2, 0).numpy()
        mismatches["image"] += not np.array_equal(image, images[i])
        # (CHUNK, 8): actions i … i + CHUNK - 1, indices clamped to the episode's last frame
        chunk = item["action"].numpy()
        mismatches["action"] += not np.array_equal(chunk[0], actions[i])
        want = actions[np.minimum(np.arange(i, i + CHUNK), end - 1)]
        mismatches["action_chunk"] += not np.array_equal(chunk, want)
        pad = np.arange(i, i + CHUNK) >= end
        mismatches["action_is_pad"] += not np.array_equal(item["action_is_pad"].numpy(), pad)
        same_state = np.array_equal(item["observation.state"].numpy(), expected["state"][i])
        same_env = np.array_equal(
            item["observation.environment_state"].numpy(), expected["environment_state"][i]
        )
        mismatches["state"] += not (same_state and same_env)
        tasks.add(item["task"])
        assert int(item["episode_index"]) == episode and int(item["index"]) == i
    return {"mismatches": mismatches, "tasks": sorted(repr(t) for t in tasks)}


def train_act(dataset: LeRobotDataset, config: ACTConfig) -> list[float]:
    """STEPS optimizer steps of ACT on CPU, the loop of lerobot-train without accelerate: the
    preprocessor normalizes with the export's stats.json, the policy's forward gives the loss, the
    gradient is clipped as ACT's optimizer preset says. Returns the losses."""
    torch.manual_seed(0)
    policy = ACTPolicy(config)
    policy.train()
    preprocessor, _ = make_pre_post_processors(config, dataset_stats=dataset.meta.stats)
    preset = config.get_optimizer_preset()
    optimizer = preset.build(policy.get_optim_params())
    loader = torch.utils.data.DataLoader(dataset, batch_size=BATCH, shuffle=True, num_workers=0)
    losses: list[float] = []
    batches = iter(loader)
    for _ in range(STEPS):
        batch = preprocessor(next(batches))
        loss, _ = policy.forward(batch)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(policy.parameters(), preset.grad_clip_norm)
        optimizer.step()
        optimizer.zero_grad()
        losses.append(float(loss.detach()))
    return losses


def main(export_dir: Path, expected_path: Path) -> dict[str, Any]:
    """Load the export with lerobot, check it against the source, train ACT a few steps."""
    started = time.perf_counter()
    expected = np.load(expected_path)
    meta = LeRobotDatasetMetadata("local/x", root=export_dir)
    features = dataset_to_policy_features(meta.features)
    # The policy's features come from the dataset's, as lerobot's make_policy takes them; no
    # pretrained ResNet weights (a download), and the output is the action alone.
    config = ACTConfig(
        input_features={k: f for k, f in features.items() if f.type is not FeatureType.ACTION},
        output_features={k: f for k, f in features.items() if f.type is FeatureType.ACTION},
        chunk_size=CHUNK,
        n_action_steps=CHUNK,
        pretrained_backbone_weights=None,
        device="cpu",
    )
    # The action's delta_timestamps as lerobot-train derives them from the policy: 0, 1/fps, …
    delta_timestamps = resolve_delta_timestamps(config, meta)
    dataset = LeRobotDataset("local/x", root=export_dir, delta_timestamps=delta_timestamps)
    loaded = time.perf_counter()
    report: dict[str, Any] = {
        "lerobot": lerobot.__version__,
        "torch": torch.__version__,
        "frames": len(dataset),
        "episodes": dataset.num_episodes,
        "fps": dataset.fps,
        "delta_timestamps": delta_timestamps,
        **check_frames(dataset, expected),
    }
    checked = time.perf_counter()
    report["losses"] = train_act(dataset, config)
    report["image_features"] = list(config.image_features)
    report["seconds"] = {
        "load": round(loaded - started, 2),
        "check": round(checked - loaded, 2),
        "train": round(time.perf_counter() - checked, 2),
    }
    report["morphgym_imported"] = any(m.split(".")[0] == "morphgym" for m in sys.modules)
    return report


if __name__ == "__main__":
    torch.set_num_threads(2)  # this machine's two cores; more threads only contend
    print(json.dumps(main(Path(sys.argv[1]), Path(sys.argv[2]))))
