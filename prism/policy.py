"""A trained MAGIC policy: π_R (onboard) and π_P (privileged), acting on env observations."""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal, get_args

import numpy as np
import torch

from prism.checkpoint import load_checkpoint
from prism.config import PRISMConfig
from prism.errors import CheckpointError, ConfigError, ObservationError
from prism.model import MagicModel, build_model
from prism.schema import ACTION_DIM, ACTION_QUAT, LOWDIM_WIDTHS, flatten_privileged
from prism.stats import Statistics

Mode = Literal["onboard", "privileged"]
Precision = Literal["float32", "bfloat16"]
Weights = Literal["auto", "raw", "ema"]
WEIGHTS: tuple[str, ...] = ("auto", "raw", "ema")
_DTYPES = {"float32": torch.float32, "bfloat16": torch.bfloat16}
_INPUTS: dict[str, tuple[str, ...]] = {
    "onboard": ("image", "goal", "task", "morph"),
    "privileged": ("privileged", "task", "morph"),
}


def observation_batch(
    obs: Mapping[str, Any], mode: Mode, image_size: int, proprioception: bool = False
) -> tuple[dict[str, np.ndarray], bool]:
    """Check an env observation (one, or a batch with a leading axis B) and make a model batch;
    `proprioception`: onboard mode reads `privileged` too (`model.onboard_state`).

    Returns:
        `(batch, single)`: arrays with a leading axis B, and whether `obs` was one observation.

    Raises:
        ObservationError: a key is missing, or an array has the wrong shape or dtype.
    """
    keys = _INPUTS[mode] + (("privileged",) if proprioception and mode == "onboard" else ())
    missing = [key for key in keys if key not in obs]
    if missing:
        raise ObservationError(
            f"mode {mode!r} needs observation keys {list(keys)}; missing {missing}"
        )
    morph = np.asarray(obs["morph"], dtype=np.float32)
    single = morph.ndim == 1
    batch: dict[str, np.ndarray] = {}
    for key in keys:
        if key == "image":
            value = np.asarray(obs["image"])
            expected: tuple[int, ...] = (image_size, image_size, 3)
            if value.dtype != np.uint8:
                raise ObservationError(f"image must be uint8, got {value.dtype}")
        elif key == "privileged":
            if not isinstance(obs["privileged"], Mapping):
                raise ObservationError("privileged must be a dict of arrays by key")
            value = flatten_privileged(obs["privileged"])
            expected = value.shape[-1:]
        else:
            value = np.asarray(obs[key], dtype=np.float32)
            expected = (LOWDIM_WIDTHS[key],)
        given = value.shape
        value = value[None] if single else value
        if value.ndim != len(expected) + 1 or value.shape[1:] != expected:
            raise ObservationError(
                f"{key} has shape {given}; expected {expected} for one observation "
                f"or (B, {', '.join(map(str, expected))}) for a batch"
            )
        batch[key] = np.require(value, requirements=["C", "W"])  # torch needs writable arrays
    sizes = {key: len(value) for key, value in batch.items()}
    if len(set(sizes.values())) > 1:
        raise ObservationError(f"observation arrays disagree on the batch size: {sizes}")
    return batch, single


class Policy:
    """The onboard policy π_R = π(z_R, z_M) and the privileged policy π_P = π(z_P, z_M).

    Args:
        model: the trained network (with its statistics).
        config: the configuration it was trained with.
        step: the optimiser steps it was trained for.
        precision: dtype of the image encoder's convolutions when acting. ``float32`` is the
            network as trained. ``bfloat16`` is for inference only: on a CPU with native
            bfloat16 (AVX512-BF16 or AMX) the convolutions run ~2× faster at 150², and the
            experiments' policies succeed as often within the noise (docs/performance.md,
            "Evaluation"); on other CPUs it is slower. The MLPs and π_P always run in float32.

    `act` runs the image encoder's CNN from `ImageEncoder.pixel_cnn`, a copy that is made again
    whenever the model's CNN weights have changed since (a training step, `load_state_dict`).
    """

    def __init__(
        self,
        model: MagicModel,
        config: PRISMConfig,
        step: int = 0,
        precision: Precision = "float32",
    ) -> None:
        if precision not in _DTYPES:
            raise ConfigError(f"precision={precision!r} is not one of {list(_DTYPES)}")
        self.model = model
        self.config = config
        self.step = step
        self.precision = precision
        self._dtype = _DTYPES[precision]
        self._pixel_cnn: torch.nn.Module | None = None
        self._pixel_key: tuple[Any, ...] = ()

    def _cnn(self) -> torch.nn.Module:
        """`ImageEncoder.pixel_cnn`, rebuilt when the CNN's weights changed (their version
        counters move with every in-place update) or moved to another device."""
        params = list(self.model.onboard_encoder.cnn.parameters())
        key = (params[0].device, *(p._version for p in params))
        if self._pixel_cnn is None or key != self._pixel_key:
            self._pixel_cnn = self.model.onboard_encoder.pixel_cnn(self._dtype)
            self._pixel_key = key
        return self._pixel_cnn

    @property
    def stats(self) -> Statistics:
        """The normalisation statistics of the training data."""
        return self.model.normalizer.stats

    @property
    def device(self) -> torch.device:
        """Device of the weights."""
        return self.model.device

    @property
    def rotation_action(self) -> str:
        """What the quaternion of `act`'s action is: `delta` (a turn) or `target` (a world-frame
        orientation); make the env with the same `rotation_action`."""
        return self.config.rotation_action

    def act(self, obs: Mapping[str, Any], mode: Mode = "onboard") -> np.ndarray:
        """Actions for one observation or a batch, in the env's format.

        Args:
            obs: the env's observation dict: `image` (H, W, 3) uint8, `goal` (7,), `task` (4,),
                `morph` (7,) and `privileged` (a dict of arrays), each with a leading axis B for a
                batch. `onboard` reads image, goal, task and morph; `privileged` reads privileged,
                task and morph.
            mode: `onboard` (π_R, what a deployed robot can run) or `privileged` (π_P).

        Returns:
            `(8,)` float32, or `(B, 8)` for a batch: dx, dy, dz [m], unit quaternion wxyz,
            finger in [0, 1].

        Raises:
            ConfigError: an unknown mode, or a mode whose encoder the policy's regime did not train.
            ObservationError: a missing key or a wrongly shaped array.
        """
        if mode not in get_args(Mode):
            raise ConfigError(f"mode={mode!r} is not one of {list(get_args(Mode))}")
        trained = self.config.uses_onboard if mode == "onboard" else self.config.uses_privileged
        if not trained:
            other = "privileged" if mode == "onboard" else "onboard"
            raise ConfigError(
                f"mode {mode!r} uses an encoder that regime {self.config.regime!r} does not train; "
                f"use mode={other!r}"
            )
        proprioception = bool(self.model.cfg.onboard_state)  # R reads privileged entries
        batch, single = observation_batch(obs, mode, self.stats.image_size, proprioception)
        model = self.model
        cnn = self._cnn() if mode == "onboard" else None
        with torch.inference_mode():
            tensors = {key: torch.from_numpy(value) for key, value in batch.items()}
            pixels = tensors.pop("image", None)
            inputs = model.prepare(tensors)
            if cnn is None:
                z = model.encode_privileged(inputs)
            else:  # the uint8 pixels go straight to the CNN (`ImageEncoder.pixel_cnn`)
                assert pixels is not None
                x = pixels.to(model.device).permute(0, 3, 1, 2).to(self._dtype).sub_(127.5)
                encoder, task = model.onboard_encoder, inputs["task"]
                features = encoder.features(x, task, cnn)
                z = encoder.embed(
                    features, model.onboard_goal(inputs), task, model.onboard_state(inputs)
                )
            action = model.to_env_action(model.policy(z, model.encode_morph(inputs)))
        out = action.cpu().numpy().astype(np.float32)
        return out[0] if single else out


def load_policy(
    path: str | Path,
    device: str | torch.device = "cpu",
    precision: Precision = "float32",
    weights: Weights = "auto",
) -> Policy:
    """Load a policy from a run folder (its latest checkpoint) or a checkpoint file.

    Args:
        path: a run folder or a checkpoint file.
        device: where the weights go.
        precision: ``float32`` (as trained) or ``bfloat16`` convolutions; see `Policy`.
        weights: ``auto`` (the moving average of a run with ``ema_decay``, else the optimiser's
            weights), ``raw`` (the optimiser's weights) or ``ema`` (the average; an error without).

    Raises:
        CheckpointError: see `load_checkpoint`; the weights do not fit the saved config; or
            ``weights="ema"`` for a run that kept no average.
        ConfigError: an unknown precision or weights.
    """
    if precision not in _DTYPES:
        raise ConfigError(f"precision={precision!r} is not one of {list(_DTYPES)}")
    if weights not in WEIGHTS:
        raise ConfigError(f"weights={weights!r} is not one of {list(WEIGHTS)}")
    checkpoint = load_checkpoint(path, map_location=device)
    if weights == "ema" and checkpoint.ema is None:
        raise CheckpointError(
            f"{path}: weights='ema' asked, but the run kept no moving average (ema_decay "
            f"{checkpoint.config.ema_decay}); use 'auto' or 'raw'"
        )
    state = checkpoint.model if weights == "raw" or checkpoint.ema is None else checkpoint.ema
    model = build_model(checkpoint.config.model, checkpoint.stats, device)
    try:
        model.load_state_dict(state)
    except RuntimeError as err:
        raise CheckpointError(
            f"{path}: the weights do not fit the saved model config: {err}"
        ) from err
    model.eval()
    return Policy(model, checkpoint.config, checkpoint.step, precision)


#: The file that makes a folder an ensemble of trained runs (`write_ensemble`, `load_acting`).
ENSEMBLE_FILE = "ensemble.json"


def combine_actions(actions: np.ndarray) -> np.ndarray:
    """The ensemble's action from its members' env actions `(M, ..., 8)` → `(..., 8)`.

    xyz and finger are the members' mean. The quaternions are averaged after each is turned to
    the first member's hemisphere (q and −q are one orientation) and the mean normalised: for
    orientations within a few tens of degrees of each other this is the chordal L2 mean, the
    rotation nearest all of them (Hartley et al. 2013). With one member it is that member's action.
    """
    actions = np.asarray(actions, dtype=np.float32)
    if actions.ndim < 2 or actions.shape[-1] != ACTION_DIM:
        raise ObservationError(
            f"combine_actions needs (M, ..., {ACTION_DIM}) actions; got {actions.shape}"
        )
    quats = actions[..., ACTION_QUAT]
    signs = np.where(np.sum(quats * quats[:1], axis=-1, keepdims=True) < 0, -1.0, 1.0)
    quat = np.mean(quats * signs, axis=0)
    quat /= np.maximum(np.linalg.norm(quat, axis=-1, keepdims=True), 1e-8)
    out = np.mean(actions, axis=0)
    out[..., ACTION_QUAT] = quat
    return out.astype(np.float32)


class PolicyEnsemble:
    """Several trained policies acting as one: each acts on the observation, and the actions are
    combined (`combine_actions`). Beyond the paper: training seeds of one configuration differ in
    closed loop by more than their training losses do (docs/results.md), and an average of their
    actions keeps what they agree on.

    The members must act alike: the same image size, rotation action and regime. `stats`,
    `config` and `rotation_action` are the first member's; `step` the smallest.
    """

    def __init__(self, members: list[Policy]) -> None:
        if len(members) < 2:
            raise ConfigError(f"an ensemble needs at least two policies, got {len(members)}")
        first = members[0]
        for m in members[1:]:
            for what, a, b in (
                ("image size", first.stats.image_size, m.stats.image_size),
                ("rotation_action", first.rotation_action, m.rotation_action),
                ("regime", first.config.regime, m.config.regime),
            ):
                if a != b:
                    raise ConfigError(
                        f"ensemble members disagree on their {what}: {a!r} ({first.config.out}) "
                        f"against {b!r} ({m.config.out})"
                    )
        self.members = members

    @property
    def stats(self) -> Statistics:
        return self.members[0].stats

    @property
    def config(self) -> PRISMConfig:
        return self.members[0].config

    @property
    def step(self) -> int:
        return min(m.step for m in self.members)

    @property
    def rotation_action(self) -> str:
        return self.members[0].rotation_action

    def act(self, obs: Mapping[str, Any], mode: Mode = "onboard") -> np.ndarray:
        """`Policy.act` of every member on `obs`, combined: `(8,)` or `(B, 8)`."""
        return combine_actions(np.stack([m.act(obs, mode) for m in self.members]))


def write_ensemble(out: str | Path, members: list[str | Path]) -> Path:
    """Make `out` an ensemble of the trained runs (or checkpoints) `members`: writes
    `out/ensemble.json` with their absolute paths; `load_acting(out)` loads it. Checks that each
    member loads and that they act alike (`PolicyEnsemble`)."""
    PolicyEnsemble([load_policy(m) for m in members])  # refuses members that cannot act together
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / ENSEMBLE_FILE
    path.write_text(json.dumps({"members": [str(Path(m).resolve()) for m in members]}, indent=1))
    return path


def ensemble_members(path: str | Path) -> list[Path] | None:
    """The member runs of the ensemble folder (or file) `path`, or None when it is no ensemble."""
    path = Path(path)
    file = path if path.name == ENSEMBLE_FILE else path / ENSEMBLE_FILE
    if not file.is_file():
        return None
    try:
        members = json.loads(file.read_text())["members"]
    except (ValueError, KeyError, TypeError) as err:
        raise CheckpointError(f"{file}: not an ensemble file ({err})") from err
    return [Path(m) for m in members]


def load_acting(
    path: str | Path,
    device: str | torch.device = "cpu",
    precision: Precision = "float32",
    weights: Weights = "auto",
) -> Policy | PolicyEnsemble:
    """`load_policy(path)`, or the `PolicyEnsemble` of its members where `path` holds an
    `ensemble.json` (`write_ensemble`); each member is loaded with the same arguments."""
    members = ensemble_members(path)
    if members is None:
        return load_policy(path, device, precision, weights)
    return PolicyEnsemble([load_policy(m, device, precision, weights) for m in members])
