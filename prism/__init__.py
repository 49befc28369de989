"""prism: PRISM training (privileged single-stage learning via latent alignment) of MAGIC policies.

Reads the demonstration datasets `morphgym` writes and takes observations as arrays; it never
imports the simulator.

    from prism import PRISMConfig, Trainer, load_policy
    Trainer(PRISMConfig(out="runs/pick", steps=2000)).fit("data/pick")
    policy = load_policy("runs/pick")
    action = policy.act(obs, mode="onboard")

What lives here:

- `config`: `PRISMConfig` (with `ModelConfig`, `AugmentConfig`), the one object the `Trainer` takes.
- `schema`: the data contract: dataset format, privileged keys and widths, the action layout.
- `data`: `PrismDataset` over HDF5 shards and the `StepBatchSampler` that draws its batches.
- `stats`: the normalisation `Statistics`, computed once from a dataset and saved with the model.
- `augment`: occlusion augmentation (Cutout / CoarseDropout) of onboard images, in torch.
- `model`: `MagicModel`: the encoders R (onboard), P (privileged), M (morphology) and the head π.
- `losses`: the PRISM losses: behaviour cloning and latent alignment.
- `trainer`: the `Trainer`: one run of a regime on a dataset, logged, checkpointed, resumable.
- `checkpoint`: the one-file checkpoint, loadable with `torch.load(weights_only=True)`.
- `policy`: `Policy` (π_R onboard, π_P privileged) acting on env observations, and `load_policy`;
  `ChunkFollower` executes a chunked head's temporal ensemble (`model.action_chunk`).
- `cli`: `magic train`, its options generated from `PRISMConfig`.
- `errors`: `PrismError` and its subclasses.

The names below load on first use, so that importing a config (`from prism.config import
PRISMConfig`, as `magic run --help` does) loads no torch.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from prism.augment import augment_images
    from prism.checkpoint import Checkpoint, load_checkpoint, save_checkpoint
    from prism.config import AugmentConfig, ModelConfig, PRISMConfig
    from prism.data import PrismDataset, StepBatchSampler
    from prism.errors import (
        CheckpointError,
        ConfigError,
        DatasetError,
        ObservationError,
        PrismError,
        ShapeError,
    )
    from prism.losses import align_loss, alignment_distance, bc_loss, quaternion_angle
    from prism.model import MagicModel
    from prism.policy import (
        ChunkFollower,
        Policy,
        PolicyEnsemble,
        combine_actions,
        load_acting,
        load_policy,
        temporal_ensemble,
        write_ensemble,
    )
    from prism.schema import PRIVILEGED_KEYS, PRIVILEGED_SIZES, TASKS, flatten_privileged
    from prism.stats import Statistics
    from prism.trainer import Trainer, snapshot_folder, snapshots

#: public name -> the submodule that defines it
_EXPORTS: dict[str, str] = {
    "augment_images": "prism.augment",
    "Checkpoint": "prism.checkpoint",
    "load_checkpoint": "prism.checkpoint",
    "save_checkpoint": "prism.checkpoint",
    "AugmentConfig": "prism.config",
    "ModelConfig": "prism.config",
    "PRISMConfig": "prism.config",
    "PrismDataset": "prism.data",
    "StepBatchSampler": "prism.data",
    "CheckpointError": "prism.errors",
    "ConfigError": "prism.errors",
    "DatasetError": "prism.errors",
    "ObservationError": "prism.errors",
    "PrismError": "prism.errors",
    "ShapeError": "prism.errors",
    "align_loss": "prism.losses",
    "alignment_distance": "prism.losses",
    "bc_loss": "prism.losses",
    "quaternion_angle": "prism.losses",
    "MagicModel": "prism.model",
    "ChunkFollower": "prism.policy",
    "Policy": "prism.policy",
    "PolicyEnsemble": "prism.policy",
    "combine_actions": "prism.policy",
    "load_acting": "prism.policy",
    "load_policy": "prism.policy",
    "temporal_ensemble": "prism.policy",
    "write_ensemble": "prism.policy",
    "PRIVILEGED_KEYS": "prism.schema",
    "PRIVILEGED_SIZES": "prism.schema",
    "TASKS": "prism.schema",
    "flatten_privileged": "prism.schema",
    "Statistics": "prism.stats",
    "Trainer": "prism.trainer",
    "snapshot_folder": "prism.trainer",
    "snapshots": "prism.trainer",
}

__all__ = [
    "PRIVILEGED_KEYS",
    "PRIVILEGED_SIZES",
    "TASKS",
    "AugmentConfig",
    "Checkpoint",
    "CheckpointError",
    "ChunkFollower",
    "ConfigError",
    "DatasetError",
    "MagicModel",
    "ModelConfig",
    "ObservationError",
    "PRISMConfig",
    "Policy",
    "PolicyEnsemble",
    "PrismDataset",
    "PrismError",
    "ShapeError",
    "Statistics",
    "StepBatchSampler",
    "Trainer",
    "align_loss",
    "alignment_distance",
    "augment_images",
    "bc_loss",
    "combine_actions",
    "flatten_privileged",
    "load_acting",
    "load_checkpoint",
    "load_policy",
    "quaternion_angle",
    "save_checkpoint",
    "snapshot_folder",
    "snapshots",
    "temporal_ensemble",
    "write_ensemble",
]


def __getattr__(name: str) -> Any:
    if name not in _EXPORTS:
        raise AttributeError(f"module 'prism' has no attribute {name!r}")
    value = getattr(importlib.import_module(_EXPORTS[name]), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
