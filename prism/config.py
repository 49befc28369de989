"""Configuration of a PRISM run: one frozen dataclass per concern, validated on construction.

`PRISMConfig` is the single object the `Trainer` takes; the `magic train` options are generated
from it (nested fields become `--model.image-encoder`, `--augment.prob`, …).
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, get_args

from prism.errors import ConfigError
from prism.schema import PRIVILEGED_KEYS

Regime = Literal["prism", "two-stage", "onboard-bc", "privileged-bc"]
ImageEncoderName = Literal["small", "wide", "keypoint"]
AlignLossName = Literal["huber", "mse"]
StopGradient = Literal["none", "onboard", "privileged"]
AlignReduction = Literal["mean", "sum"]
RotationAction = Literal["delta", "target"]
LRSchedule = Literal["constant", "cosine"]

_DEVICE = re.compile(r"^(auto|cpu|mps|cuda(:\d+)?)$")


def _check_choice(name: str, value: object, choices: object) -> None:
    valid = get_args(choices)
    if value not in valid:
        raise ConfigError(f"{name}={value!r} is not one of {list(valid)}")


def _finite(value: object) -> bool:
    """`value` is a finite real number (not a bool)."""
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _check_positive(name: str, value: float, *, allow_zero: bool = False) -> None:
    if not (value >= 0 if allow_zero else value > 0):
        bound = ">= 0" if allow_zero else "> 0"
        raise ConfigError(f"{name}={value!r} must be {bound}")


@dataclass(frozen=True)
class ModelConfig:
    """Sizes of the encoders R, P, M and of the policy head π."""

    image_encoder: ImageEncoderName = "small"
    """CNN of encoder R: `small` (4 conv layers, 16–64 channels; trains on a CPU), `wide`
    (5 conv layers, 32–256 channels with GroupNorm; for a GPU) or `keypoint` (3 conv layers of 32
    channels at half resolution, then a spatial soft-argmax of 32 keypoints: keeps where things are
    in the image)."""
    coord_channels: bool = False
    """CoordConv: give encoder R's first convolution two more input channels, the pixel's x and y
    (Liu et al. 2018), so that it can say *where* the hand is. Beyond the paper."""
    task_film: bool = False
    """FiLM (Perez et al. 2018): the task one-hot scales and shifts the channels of every
    convolution of encoder R (zero at initialisation), so that one CNN can look for different
    things in pick, place and close instead of only appending the task after the convolutions.
    Beyond the paper."""
    onboard_goal: bool = True
    """Encoder R reads the goal pose numbers (the paper's footnote: for reach o_t holds E^goal).
    False leaves the goal to the image (reach draws a marker at it): a unique goal vector per
    episode lets R key a demonstration on it instead of reading the hand. Beyond the paper."""
    embed_dim: int = 64
    """Width of the unit embeddings z_R and z_P."""
    morph_dim: int = 16
    """Width of the unit morphology embedding z_M."""
    hidden_dim: int = 256
    """Width of the hidden layers of the MLPs (P, M, the goal/task branch of R, π)."""
    state_head: tuple[str, ...] = ()
    """Privileged keys (of `prism.schema.PRIVILEGED_KEYS`) that an auxiliary head reads back from
    (z_R, z_M), standardised, e.g. `ee` (hand position, orientation, fingers); empty: no head. Beyond
    the paper: it makes encoder R report where the hand is (docs/prism.md, "State head")."""

    onboard_state: tuple[str, ...] = ()
    """Privileged keys that encoder R reads beside the image, standardised, e.g. `joints` (the arm's
    joint angles and gripper aperture: proprioception, which a real robot's encoders measure) or
    `ee_cmd` (the pose its own controller commanded); empty: none, as in the paper, which keeps the
    joints privileged. `Policy.act` then needs the observation's `privileged` in onboard mode too
    (only these keys are read). Beyond the paper: the camera then has to find the task, not the
    hand."""
    action_chunk: int = 1
    """Actions the head π predicts from one observation: those of this step and the k − 1 next
    (an action chunk, ACT, Zhao et al. 2023); 1 = one action, the paper. With k > 1 the BC loss
    averages over the chunk's slots that exist in the demonstration (only slot 0 for perturbed
    frames and DAgger rollouts, whose next labels do not continue from the frame), `Policy.act`
    returns slot 0 and the evaluator executes the temporal ensemble of the last k chunks
    (`prism.ChunkFollower`). Beyond the paper: against the compounding error of a one-frame
    policy in closed loop."""
    chunk_weight_m: float = 0.01
    """Temporal ensembling of the chunks (`action_chunk` > 1): the k predictions made for one
    step, oldest first, weigh exp(−m · i) (ACT: m = 0.01); 0 = equal weights, m > 0 favours
    the older predictions, m < 0 the newer ones. Beyond the paper."""

    def __post_init__(self) -> None:
        _check_choice("model.image_encoder", self.image_encoder, ImageEncoderName)
        chunk = self.action_chunk
        if not isinstance(chunk, int) or isinstance(chunk, bool) or chunk < 1:
            raise ConfigError(
                f"model.action_chunk={chunk!r} must be an integer >= 1 (actions predicted per "
                "observation; 1 = the paper's single action)"
            )
        m = self.chunk_weight_m
        if not _finite(m):
            raise ConfigError(
                f"model.chunk_weight_m={m!r} must be a finite number (the temporal ensemble's "
                "exp(-m·i) weights, i = 0 the oldest; ACT uses 0.01)"
            )
        for name in ("state_head", "onboard_state"):
            keys = tuple(getattr(self, name))
            object.__setattr__(self, name, keys)
            unknown = [k for k in keys if k not in PRIVILEGED_KEYS]
            if unknown or len(set(keys)) != len(keys):
                raise ConfigError(
                    f"model.{name}={list(keys)!r} must name distinct privileged keys "
                    f"of {list(PRIVILEGED_KEYS)}"
                )
        for name in ("embed_dim", "morph_dim", "hidden_dim"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise ConfigError(f"model.{name}={value!r} must be an integer >= 1")


@dataclass(frozen=True)
class AugmentConfig:
    """Occlusion augmentation of the onboard images (paper: Cutout or CoarseDropout, p = 0.5)."""

    prob: float = 0.5
    """Probability that a training image is augmented (0 turns augmentation off; `Policy.act`
    never augments); an augmented image gets Cutout or CoarseDropout, each with probability 1/2."""
    cutout_size: float = 0.2
    """Cutout: side of the one square patch, as a fraction of the image side; filled with gray."""
    dropout_p: float = 0.05
    """CoarseDropout: probability that a cell of the coarse grid is dropped (set to black)."""
    dropout_size: float = 0.1
    """CoarseDropout: side of a grid cell, as a fraction of the image side."""
    shift: int = 0
    """Random shift [px] of every training image before the occlusion (DrQ, Kostrikov et al. 2020:
    pad by `shift` repeating the border, crop back at a random offset); 0 = none. Against encoder
    R's over-fitting to the demonstrations' images. Beyond the paper."""

    def __post_init__(self) -> None:
        for name in ("prob", "dropout_p"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ConfigError(f"augment.{name}={value!r} must lie in [0, 1]")
        for name in ("cutout_size", "dropout_size"):
            value = getattr(self, name)
            if not 0.0 < value <= 1.0:
                raise ConfigError(f"augment.{name}={value!r} must lie in (0, 1]")
        if not isinstance(self.shift, int) or isinstance(self.shift, bool) or self.shift < 0:
            raise ConfigError(f"augment.shift={self.shift!r} must be an integer >= 0 (pixels)")


@dataclass(frozen=True)
class PRISMConfig:
    """A PRISM training run: regime, losses, optimisation, run folder and logging."""

    out: Path = Path("runs/prism")
    """Run folder: config.json, stats.json, checkpoint.pt and metrics.jsonl are written here."""
    regime: Regime = "prism"
    """`prism`: single stage, L = BC(π_R) + align(z_R, z_P) + BC(π_P); `two-stage`: train π_P,
    then the onboard student against the frozen teacher; `onboard-bc`: BC(π_R) only;
    `privileged-bc`: BC(π_P) only."""
    steps: int = 2000
    """Number of optimiser steps (in total, over both stages for `two-stage`)."""
    teacher_steps: int = 0
    """`two-stage` only: steps of stage I (teacher π_P); 0 = half of `steps`."""
    batch_size: int = 64
    """Samples per step."""
    lr: float = 3e-4
    """Adam learning rate (paper: 3e-4)."""
    lr_schedule: LRSchedule = "constant"
    """`constant` (the paper) or `cosine`: the rate falls from `lr` to 0 along a half cosine over
    the run's `steps` (Loshchilov & Hutter 2017), so the last steps move the weights little. The
    rate is a function of the step, so a resumed run follows the same curve. Beyond the paper."""
    weight_decay: float = 0.0
    """Decoupled weight decay (AdamW, Loshchilov & Hutter 2019): each step shrinks every weight by
    lr · weight_decay, e.g. 0.1; 0 = plain Adam (the paper). Against over-fitting: on held-out
    episodes encoder R places the hand 2–3.5× worse than on its training frames. Beyond the
    paper."""
    ema_decay: float = 0.0
    """Decay of an exponential moving average of the weights (Polyak averaging), e.g. 0.999; 0 =
    none (the paper). With it the checkpoint keeps the averaged weights beside the optimiser's, and
    the policy acts with the averaged ones (`load_policy(weights=...)` chooses). Against the noise
    of the last steps' weights, which behaviour cloning's closed loop feels. Beyond the paper."""
    seed: int = 0
    """Seed of the initial weights, the sample order and the augmentation."""
    weight_bc_onboard: float = 1.0
    """Weight of BC(π_R, â)."""
    weight_align: float = 1.0
    """Weight of L_align(z_R, z_P)."""
    weight_bc_privileged: float = 1.0
    """Weight of BC(π_P, â)."""
    weight_rotation: float = 1.0
    """Weight of the rotation angle inside L_BC (paper: 1). Our xyz and finger targets are
    standardised, so their MSE is ~1 while the angle [rad] is ~0.05: a larger weight makes the onboard
    encoder learn to see the gripper's orientation (docs/prism.md)."""
    align_loss: AlignLossName = "huber"
    """Alignment loss: `huber` (paper) or `mse`."""
    align_reduction: AlignReduction = "mean"
    """How the alignment loss reduces over the embedding entries: `mean` (the library default,
    ≈ ‖z_R − z_P‖² / 2D: with D = 64 almost no pull) or `sum` (≈ ‖z_R − z_P‖² / 2, the loss on the
    embedding as one vector). The batch is always averaged."""
    hold_weight: float = 1.0
    """Sampling weight of the hold frames (action moves the hand < 1 mm and turns it < 1°) against
    1 for the others; 1 samples uniformly (the paper). Below 1, the rare frames that carry the
    approach and the rotation are drawn more often. Beyond the paper."""
    rotation_action: RotationAction = "delta"
    """What the action's quaternion is: `delta` (the paper), the turn of this step, or `target`, the
    ee's world-frame target orientation. `target` learns it from the privileged `ee_goal`
    orientation (every waypoint of an expert has its task's goal orientation) and runs in an env
    made with `rotation_action="target"`, which turns towards it as fast as the expert does
    (`MorphEnv.delta_action`); the policy then no longer integrates a turn it must read off the
    image each step. The evaluator and DAgger follow `Policy.rotation_action`. Beyond the paper."""
    weight_state: float = 0.0
    """Weight of the state-head loss MSE(head(z_R, z_M), s[model.state_head]); needs a state head.
    Beyond the paper."""
    huber_delta: float = 1.0
    """Threshold of the Huber loss."""
    stop_gradient: StopGradient = "none"
    """`onboard`: align(sg(z_R), z_P), only P moves; `privileged`: align(z_R, sg(z_P)), only R
    moves; `none`: both."""
    model: ModelConfig = field(default_factory=ModelConfig)
    """Network sizes."""
    augment: AugmentConfig = field(default_factory=AugmentConfig)
    """Image augmentation."""
    device: str = "auto"
    """`auto` (CUDA when present, else CPU), `cpu`, `cuda`, `cuda:N` or `mps`."""
    amp: bool = True
    """Mixed precision (bfloat16 autocast) on CUDA; ignored elsewhere."""
    num_workers: int = 2
    """DataLoader worker processes (0 = load in the training process)."""
    num_threads: int = 0
    """torch intra-op CPU threads; 0 = the cores the DataLoader workers leave free (at least 1)."""
    log_every: int = 10
    """Steps between two lines of metrics.jsonl."""
    checkpoint_every: int = 500
    """Steps between two checkpoints (one is always written at the end); 0 = only at the end."""
    snapshot_every: int = 0
    """Steps between two kept copies of the checkpoint, ``snapshots/step-<N>/checkpoint.pt`` (each a
    policy `load_policy` reads, for choosing among a run's steps by validation rollouts); 0 = none
    (beyond the paper). It does not change the training."""
    init: Path | None = None
    """Start from the weights of this run folder or checkpoint (fine-tuning, e.g. a DAgger round)
    and keep its normalisation statistics; the network sizes must match."""
    resume: bool = False
    """Continue the run in `out` from its checkpoint; without it an existing run is an error."""
    progress: bool = True
    """Show a progress bar."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "out", Path(self.out))
        if self.init is not None:
            object.__setattr__(self, "init", Path(self.init))
        _check_choice("regime", self.regime, Regime)
        _check_choice("align_loss", self.align_loss, AlignLossName)
        _check_choice("stop_gradient", self.stop_gradient, StopGradient)
        _check_choice("align_reduction", self.align_reduction, AlignReduction)
        _check_choice("rotation_action", self.rotation_action, RotationAction)
        _check_choice("lr_schedule", self.lr_schedule, LRSchedule)
        if not _DEVICE.match(str(self.device)):
            raise ConfigError(
                f"device={self.device!r} is not one of 'auto', 'cpu', 'cuda', 'cuda:N', 'mps'"
            )
        for name in ("steps", "batch_size", "log_every"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise ConfigError(f"{name}={value!r} must be an integer >= 1")
        for name in (
            "teacher_steps",
            "num_workers",
            "num_threads",
            "checkpoint_every",
            "snapshot_every",
        ):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 0:
                raise ConfigError(f"{name}={value!r} must be an integer >= 0")
        _check_positive("lr", self.lr)
        _check_positive("weight_decay", self.weight_decay, allow_zero=True)
        if not 0.0 <= self.ema_decay < 1.0:
            raise ConfigError(f"ema_decay={self.ema_decay!r} must lie in [0, 1) (0 = no average)")
        _check_positive("huber_delta", self.huber_delta)
        for name in (
            "weight_bc_onboard",
            "weight_align",
            "weight_bc_privileged",
            "weight_rotation",
            "weight_state",
        ):
            _check_positive(name, getattr(self, name), allow_zero=True)
        _check_positive("hold_weight", self.hold_weight)
        if self.regime == "prism" and (
            self.weight_bc_onboard + self.weight_align + self.weight_bc_privileged == 0
        ):
            raise ConfigError("regime 'prism' needs at least one loss weight > 0; all are 0")
        if self.regime == "two-stage" and self.weight_bc_onboard + self.weight_align == 0:
            raise ConfigError(
                "regime 'two-stage' trains the student with weight_bc_onboard and weight_align; "
                "both are 0"
            )
        if self.regime == "two-stage" and self.steps < 2:
            raise ConfigError(
                f"regime 'two-stage' needs steps >= 2 (one per stage), got {self.steps}"
            )
        if self.regime == "two-stage" and self.teacher_steps >= self.steps:
            raise ConfigError(
                f"teacher_steps={self.teacher_steps} must be < steps={self.steps} for 'two-stage'"
            )
        if not isinstance(self.model, ModelConfig):
            raise ConfigError(f"model must be a ModelConfig, got {type(self.model).__name__}")
        if not isinstance(self.augment, AugmentConfig):
            raise ConfigError(
                f"augment must be an AugmentConfig, got {type(self.augment).__name__}"
            )
        if self.weight_state > 0 and not self.model.state_head:
            raise ConfigError(
                f"weight_state={self.weight_state} needs a state head: set model.state_head "
                "(e.g. --model.state-head ee)"
            )

    @property
    def stage_one_steps(self) -> int:
        """Steps of stage I of `two-stage` (0 for the other regimes)."""
        if self.regime != "two-stage":
            return 0
        return self.teacher_steps or self.steps // 2

    @property
    def uses_onboard(self) -> bool:
        """Whether the regime trains the onboard branch (encoder R)."""
        return self.regime != "privileged-bc"

    @property
    def uses_privileged(self) -> bool:
        """Whether the regime trains the privileged branch (encoder P)."""
        return self.regime != "onboard-bc"

    def to_dict(self) -> dict[str, Any]:
        """A JSON-serialisable dict (paths as strings)."""
        data = dataclasses.asdict(self)
        data["out"] = str(self.out)
        data["init"] = None if self.init is None else str(self.init)
        return data

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> PRISMConfig:
        """Inverse of `to_dict`; unknown keys are an error (a foreign or newer config)."""
        data = dict(data)
        nested = {"model": ModelConfig, "augment": AugmentConfig}
        for name, kind in nested.items():
            if name in data:
                data[name] = _build(kind, data[name], prefix=f"{name}.")
        return _build(cls, data)


def _build(cls: type, data: Any, prefix: str = "") -> Any:
    if not isinstance(data, Mapping):
        raise ConfigError(f"{prefix or 'config'} must be a mapping, got {type(data).__name__}")
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - names)
    if unknown:
        raise ConfigError(
            f"unknown config keys {[prefix + k for k in unknown]}; valid: {sorted(names)}"
        )
    return cls(**data)
