"""A trained MAGIC policy: π_R (onboard) and π_P (privileged), acting on env observations.

A policy whose head predicts action chunks (`model.action_chunk` = k > 1, beyond the paper) acts
with `act` (the chunk's first action, stateless), `act_chunk` (all k) or, as the evaluator does,
through a `ChunkFollower`, which executes the temporal ensemble of the last k chunks (ACT).
"""

from __future__ import annotations

import json
from collections import deque
from collections.abc import Mapping, Sequence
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
    obs: Mapping[str, Any],
    mode: Mode,
    image_size: int,
    proprioception: bool = False,
    morph_width: int = LOWDIM_WIDTHS["morph"],
) -> tuple[dict[str, np.ndarray], bool]:
    """Check an env observation (one, or a batch with a leading axis B) and make a model batch;
    `proprioception`: onboard mode reads `privileged` too (`model.onboard_state`); `morph_width`:
    the design vector the policy was trained on (7 links, or 10 with the camera mount).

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
            expected = (morph_width if key == "morph" else LOWDIM_WIDTHS[key],)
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

    @property
    def action_chunk(self) -> int:
        """k, the actions the head predicts per observation (`model.action_chunk`; 1: the paper)."""
        return self.model.cfg.action_chunk

    @property
    def chunk_weight_m(self) -> float:
        """m of the temporal ensemble's weights exp(−m · i) (`model.chunk_weight_m`)."""
        return self.model.cfg.chunk_weight_m

    def act(self, obs: Mapping[str, Any], mode: Mode = "onboard") -> np.ndarray:
        """Actions for one observation or a batch, in the env's format; for a chunked head the
        chunk's first action (stateless: a `ChunkFollower` ensembles the chunks over the steps).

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
        return self._act(obs, mode, chunk=False)

    def act_chunk(self, obs: Mapping[str, Any], mode: Mode = "onboard") -> np.ndarray:
        """The head's whole chunk for one observation or a batch, each action in the env's format.

        Args:
            obs, mode: as for `act`.

        Returns:
            `(k, 8)` float32, or `(B, k, 8)` for a batch, k = `action_chunk`: slot j is the action
            for j steps after the observation's (slot 0 is `act`'s), each as `act` returns one.

        Raises:
            ConfigError, ObservationError: as `act`.
        """
        return self._act(obs, mode, chunk=True)

    def _act(self, obs: Mapping[str, Any], mode: Mode, chunk: bool) -> np.ndarray:
        """`act` (`chunk` False) or `act_chunk`."""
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
        batch, single = observation_batch(
            obs, mode, self.stats.image_size, proprioception, len(self.stats.morph_mean)
        )
        model = self.model
        cnn = self._cnn() if mode == "onboard" else None
        with torch.inference_mode():
            tensors = {key: torch.from_numpy(value) for key, value in batch.items()}
            # the uint8 pixels go straight to the CNN (`ImageEncoder.pixel_cnn`)
            inputs = model.prepare(tensors, pixels=True)
            if cnn is None:
                z = model.encode_privileged(inputs)
            else:
                z = model.encode_onboard(inputs, cnn)
            head = model.policy_chunk if chunk else model.policy
            action = model.to_env_action(head(z, model.encode_morph(inputs)))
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


def combine_actions(actions: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """One action from several env actions `(M, ..., 8)` → `(..., 8)`: an ensemble's members', or
    the predictions of several chunks for one step (`temporal_ensemble`).

    xyz and finger are the (weighted) mean. The quaternions are averaged after each is turned to
    the first one's hemisphere (q and −q are one orientation) and the mean normalised: for
    orientations within a few tens of degrees of each other this is the chordal L2 mean, the
    rotation nearest all of them (Hartley et al. 2013). With one action it is that action.

    Args:
        actions: `(M, ..., 8)` env actions.
        weights: optional `(M,)` weights >= 0 with a positive sum (normalised here); None: equal.

    Raises:
        ObservationError: `actions` are not `(M, ..., 8)`, or bad `weights`.
    """
    actions = np.asarray(actions, dtype=np.float32)
    if actions.ndim < 2 or actions.shape[-1] != ACTION_DIM:
        raise ObservationError(
            f"combine_actions needs (M, ..., {ACTION_DIM}) actions; got {actions.shape}"
        )
    if weights is not None:
        weights = np.asarray(weights, dtype=np.float64)
        if weights.shape != actions.shape[:1] or not np.all(weights >= 0) or weights.sum() <= 0:
            raise ObservationError(
                f"combine_actions needs {actions.shape[0]} weights >= 0 with a positive sum; "
                f"got {weights.tolist()}"
            )
    quats = actions[..., ACTION_QUAT]
    signs = np.where(np.sum(quats * quats[:1], axis=-1, keepdims=True) < 0, -1.0, 1.0)
    if weights is None:
        quat = np.mean(quats * signs, axis=0)
        out = np.mean(actions, axis=0)
    else:
        quat = np.average(quats * signs, axis=0, weights=weights)
        out = np.average(actions, axis=0, weights=weights)
    quat /= np.maximum(np.linalg.norm(quat, axis=-1, keepdims=True), 1e-8)
    out[..., ACTION_QUAT] = quat
    return out.astype(np.float32)


def temporal_ensemble(chunks: np.ndarray, m: float) -> np.ndarray:
    """ACT's temporal ensemble (Zhao et al. 2023): this step's action from the last n chunks.

    Args:
        chunks: `(n, k, 8)` env-action chunks, oldest first, n <= k, the last made at this step:
            chunk i, made n − 1 − i steps ago, predicted this step in its slot n − 1 − i.
        m: the weight of the prediction of chunk i is exp(−m · i) (i = 0 the oldest).

    Returns:
        `(8,)`: `combine_actions` of the n predictions for this step with those weights.
    """
    chunks = np.asarray(chunks, dtype=np.float32)
    n = len(chunks)
    if chunks.ndim != 3 or not 1 <= n <= chunks.shape[1] or chunks.shape[-1] != ACTION_DIM:
        raise ObservationError(
            f"temporal_ensemble needs (n, k, {ACTION_DIM}) chunks with 1 <= n <= k; "
            f"got {chunks.shape}"
        )
    predictions = chunks[np.arange(n), n - 1 - np.arange(n)]  # (n, 8)
    return combine_actions(predictions, np.exp(-m * np.arange(n)))


class PolicyEnsemble:
    """Several trained policies acting as one: each acts on the observation, and the actions are
    combined (`combine_actions`). Beyond the paper: training seeds of one configuration differ in
    closed loop by more than their training losses do (docs/results.md), and an average of their
    actions keeps what they agree on.

    The members must act alike: the same image size, rotation action, regime and action chunk
    (`model.action_chunk` and `chunk_weight_m`). `stats`, `config` and `rotation_action` are the
    first member's; `step` the smallest.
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
                ("model.action_chunk", first.action_chunk, m.action_chunk),
                ("model.chunk_weight_m", first.chunk_weight_m, m.chunk_weight_m),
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

    @property
    def action_chunk(self) -> int:
        return self.members[0].action_chunk

    @property
    def chunk_weight_m(self) -> float:
        return self.members[0].chunk_weight_m

    def act(self, obs: Mapping[str, Any], mode: Mode = "onboard") -> np.ndarray:
        """`Policy.act` of every member on `obs`, combined: `(8,)` or `(B, 8)`."""
        return combine_actions(np.stack([m.act(obs, mode) for m in self.members]))

    def act_chunk(self, obs: Mapping[str, Any], mode: Mode = "onboard") -> np.ndarray:
        """`Policy.act_chunk` of every member on `obs`, combined slot by slot: `(k, 8)` or
        `(B, k, 8)`."""
        return combine_actions(np.stack([m.act_chunk(obs, mode) for m in self.members]))


ChunkExecute = Literal["ensemble", "first"]
"""How a `ChunkFollower` executes a chunked head: ACT's temporal ensemble, or slot 0 only."""


class ChunkFollower:
    """Executes a chunked policy's temporal ensemble (ACT) in `n_slots` envs stepped together.

    Each call of `act` is the next step of the episode in each of its slots: it asks the policy
    for a chunk per slot and returns, per slot, `temporal_ensemble` of the last k chunks that slot
    received (fewer at an episode's start), weights exp(−m · i) with m the policy's
    `chunk_weight_m` or `m`. Call `reset(slot)` when a slot's episode starts. For k = 1 it is
    `policy.act`, unchanged and without state. Beyond the paper.

    Args:
        policy: a `Policy` or `PolicyEnsemble`.
        n_slots: the envs it follows.
        execute: `ensemble` (the temporal ensemble, ACT) or `first`: each step executes slot 0 of
            the chunk made at it, `policy.act`, so the chunk served only as a training target.
        m: the ensemble's m in place of the policy's (any finite number: m < 0 favours the newer
            predictions); None: the policy's `chunk_weight_m`.
    """

    def __init__(
        self,
        policy: Policy | PolicyEnsemble,
        n_slots: int,
        execute: ChunkExecute = "ensemble",
        m: float | None = None,
    ) -> None:
        if not isinstance(n_slots, int) or n_slots < 1:
            raise ConfigError(f"n_slots={n_slots!r} must be an integer >= 1")
        if execute not in get_args(ChunkExecute):
            raise ConfigError(f"execute={execute!r} is not one of {list(get_args(ChunkExecute))}")
        if m is not None and not (isinstance(m, int | float) and np.isfinite(m)):
            raise ConfigError(f"m={m!r} must be a finite number or None (the policy's)")
        self.policy = policy
        self.execute = execute
        self.k = policy.action_chunk
        self.m = policy.chunk_weight_m if m is None else float(m)
        self._chunks: list[deque[np.ndarray]] = [deque(maxlen=self.k) for _ in range(n_slots)]

    @property
    def n_slots(self) -> int:
        """The envs it follows."""
        return len(self._chunks)

    def reset(self, slot: int) -> None:
        """Forget the chunks of `slot` (its env starts an episode)."""
        self._chunks[slot].clear()

    def act(
        self, obs: Mapping[str, Any], slots: Sequence[int] | int, mode: Mode = "onboard"
    ) -> np.ndarray:
        """The actions of this step for the envs `slots`.

        Args:
            obs: a batch of observations, row r that of env `slots[r]`; or one observation when
                `slots` is one int.
            slots: the slots (distinct) the rows belong to, or one slot.
            mode: `onboard` or `privileged`, as for `Policy.act`.

        Returns:
            `(len(slots), 8)` env actions, or `(8,)` for one slot given as an int.
        """
        if self.k == 1 or self.execute == "first":
            return np.asarray(self.policy.act(obs, mode))
        if isinstance(slots, int):
            return self.follow(self.policy.act_chunk(obs, mode)[None], [slots])[0]
        return self.follow(self.policy.act_chunk(obs, mode), slots)

    def follow(self, chunks: np.ndarray, slots: Sequence[int]) -> np.ndarray:
        """Take the chunks `(len(slots), k, 8)` made at this step and return this step's
        ensembled actions `(len(slots), 8)` (what `act` does after asking the policy)."""
        chunks = np.asarray(chunks, dtype=np.float32)
        if chunks.shape != (len(slots), self.k, ACTION_DIM) or len(set(slots)) != len(slots):
            raise ObservationError(
                f"follow needs one chunk ({self.k}, {ACTION_DIM}) per distinct slot; got chunks "
                f"{chunks.shape} for slots {list(slots)}"
            )
        out = np.empty((len(slots), ACTION_DIM), dtype=np.float32)
        for row, slot in enumerate(slots):
            history = self._chunks[slot]
            history.append(chunks[row])
            out[row] = temporal_ensemble(np.stack(history), self.m)
        return out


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
