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
"""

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
