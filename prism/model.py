"""The MAGIC network: encoders R (onboard), P (privileged), M (morphology) and the policy head π.

Each encoder ends in an L2 normalisation, so z_R, z_P ∈ R^D and z_M ∈ R^Dm are unit vectors. The
head maps (z, z_M) to an action in the model's space (standardised xyz and finger, raw quaternion),
or with `model.action_chunk` = k > 1 to the k actions of this step and the next (a chunk);
π_R = π(z_R, z_M) and π_P = π(z_P, z_M) share it.
"""

from __future__ import annotations

import copy
import itertools
from collections.abc import Mapping

import torch
import torch.nn.functional as F
from torch import nn

from prism.config import ImageEncoderName, ModelConfig
from prism.errors import ConfigError
from prism.schema import (
    ACTION_DIM,
    ACTION_FINGER,
    ACTION_QUAT,
    ACTION_XYZ,
    GOAL_DIM,
    PRIVILEGED_DIM,
    TASK_DIM,
    privileged_columns,
)
from prism.stats import Normalizer, Statistics

# (out channels, kernel, stride) per conv layer, and whether to GroupNorm after each.
_CNN_LAYERS: dict[str, tuple[list[tuple[int, int, int]], bool]] = {
    "small": ([(16, 5, 2), (32, 3, 2), (32, 3, 2), (64, 3, 2)], False),
    "wide": ([(32, 5, 2), (64, 3, 2), (128, 3, 2), (256, 3, 2), (256, 3, 1)], True),
}
_POOLED = 4  # the feature map is pooled to 4 × 4 whatever the image size
# `keypoint`: conv layers that keep a fine feature map, then a spatial soft-argmax per channel.
_KEYPOINT_LAYERS = [(32, 5, 2), (32, 3, 1), (32, 3, 1)]
_KEYPOINTS = 32


def mlp(sizes: list[int]) -> nn.Sequential:
    """Linear layers with ReLU between them (none after the last)."""
    layers: list[nn.Module] = []
    for i, (n_in, n_out) in enumerate(itertools.pairwise(sizes)):
        layers.append(nn.Linear(n_in, n_out))
        if i < len(sizes) - 2:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


class SpatialSoftArgmax(nn.Module):
    """Expected image coordinates (x, y ∈ [-1, 1]) of each channel's softmax over the pixels.

    Deep spatial autoencoders (Finn et al. 2016) and visuomotor policies (Levine et al. 2016) use it:
    it keeps *where* a feature is at sub-pixel precision, which average pooling throws away, and the
    reach task is exactly "where is my hand against the goal". The temperature is learned.
    """

    def __init__(self) -> None:
        super().__init__()
        self.log_temperature = nn.Parameter(torch.zeros(()))

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        """(B, C, H, W) → (B, 2C): x then y of each channel."""
        b, c, h, w = features.shape
        logits = features.reshape(b, c, h * w) / self.log_temperature.exp()
        weights = torch.softmax(logits, dim=-1).reshape(b, c, h, w)
        ys = torch.linspace(-1.0, 1.0, h, device=features.device, dtype=weights.dtype)
        xs = torch.linspace(-1.0, 1.0, w, device=features.device, dtype=weights.dtype)
        x = (weights.sum(dim=2) * xs).sum(dim=-1)
        y = (weights.sum(dim=3) * ys).sum(dim=-1)
        return torch.cat([x, y], dim=-1)


class AddCoords(nn.Module):
    """CoordConv (Liu et al. 2018): appends two channels, x and y ∈ [-scale, scale], to the image.

    Plain convolutions are translation-equivariant and regress image coordinates poorly; the two
    channels let the first layer know where it is. `scale` is 1 for the training path's centred
    image and 255 in `ImageEncoder.pixel_cnn`, whose first convolution divides everything by 255.
    """

    def __init__(self, scale: float = 1.0) -> None:
        super().__init__()
        self.scale = scale

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        """(B, C, H, W) → (B, C + 2, H, W)."""
        b, _, h, w = image.shape
        ys = torch.linspace(-self.scale, self.scale, h, device=image.device, dtype=image.dtype)
        xs = torch.linspace(-self.scale, self.scale, w, device=image.device, dtype=image.dtype)
        grid = torch.stack(torch.meshgrid(xs, ys, indexing="xy")).expand(b, 2, h, w)
        return torch.cat([image, grid.contiguous(memory_format=torch.channels_last)], dim=1)


def _conv_stack(
    layers: list[tuple[int, int, int]], norm: bool, coords: bool = False
) -> tuple[list[nn.Module], int]:
    convs: list[nn.Module] = [AddCoords()] if coords else []
    channels = 5 if coords else 3
    for out, kernel, stride in layers:
        convs.append(nn.Conv2d(channels, out, kernel, stride, padding=kernel // 2))
        if norm:
            convs.append(nn.GroupNorm(8, out))
        convs.append(nn.ReLU())
        channels = out
    return convs, channels


class ImageEncoder(nn.Module):
    """Encoder R: CNN over the onboard image, joined with the goal pose and the task one-hot.

    The goal is the paper's footnote (for reach the onboard observation holds the goal); the task
    one-hot lets one network serve every task. With `film` the task also scales and shifts the
    channels of every convolution (FiLM, Perez et al. 2018) before its ReLU: γ, β = Linear(task),
    applied as `x · (1 + γ) + β`, zero at initialisation, so training starts from the plain CNN and
    each task can pick its own features out of the shared ones.
    """

    def __init__(
        self,
        cnn: ImageEncoderName,
        hidden: int,
        embed: int,
        coords: bool = False,
        film: bool = False,
        state: int = 0,
    ) -> None:
        super().__init__()
        if cnn == "keypoint":
            layers, norm = _KEYPOINT_LAYERS, False
            convs, channels = _conv_stack(layers, norm, coords=coords)
            convs += [nn.Conv2d(channels, _KEYPOINTS, 1), SpatialSoftArgmax()]
            width = 2 * _KEYPOINTS
        else:
            layers, norm = _CNN_LAYERS[cnn]
            convs, channels = _conv_stack(layers, norm, coords)
            convs += [nn.AdaptiveAvgPool2d(_POOLED), nn.Flatten()]
            width = channels * _POOLED**2
        self.cnn = nn.Sequential(*convs)
        # one (γ, β) map per ReLU of the stack, i.e. per convolution of `layers`
        maps = [nn.Linear(TASK_DIM, 2 * out) for out, _, _ in layers] if film else []
        for linear in maps:
            nn.init.zeros_(linear.weight)
            nn.init.zeros_(linear.bias)
        self.film = nn.ModuleList(maps) if film else None
        self.image_fc = nn.Sequential(nn.Linear(width, hidden), nn.ReLU())
        self.fuse = mlp([hidden + GOAL_DIM + TASK_DIM + state, hidden, embed])

    def forward(
        self,
        image: torch.Tensor,
        goal: torch.Tensor,
        task: torch.Tensor,
        state: torch.Tensor | None = None,
        cnn: nn.Module | None = None,
    ) -> torch.Tensor:
        """`image` (B, 3, H, W) in [0, 1], `goal` (B, 7) standardised, `task` (B, 4), and `state`
        (B, k) standardised when the encoder reads one → (B, D). With `cnn`, a `pixel_cnn` copy
        (acting), `image` is the (B, 3, H, W) uint8 pixels as they come."""
        if cnn is None:
            x = image - 0.5
        else:  # one pass over the pixels, in the copy's dtype (`pixel_cnn`)
            x = image.to(next(cnn.parameters()).dtype).sub_(127.5)
        return self.embed(self.features(x, task, cnn), goal, task, state)

    def features(
        self, x: torch.Tensor, task: torch.Tensor, cnn: nn.Module | None = None
    ) -> torch.Tensor:
        """The CNN's output for its input `x` (`self.cnn`'s, or that of `cnn`, a `pixel_cnn` copy),
        with the task's FiLM before each ReLU when the encoder has it."""
        cnn = self.cnn if cnn is None else cnn
        if self.film is None:
            return cnn(x)
        films = iter(self.film)
        for layer in cnn.children():
            if isinstance(layer, nn.ReLU):
                gamma, beta = next(films)(task.float()).to(x.dtype)[..., None, None].chunk(2, dim=1)
                x = x * (1.0 + gamma) + beta
            x = layer(x)
        return x

    def embed(
        self,
        features: torch.Tensor,
        goal: torch.Tensor,
        task: torch.Tensor,
        state: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """z_R (B, D) from the CNN's output `features` (any float dtype; the rest runs in float32)."""
        x = self.image_fc(features.float())
        parts = [x, goal, task] if state is None else [x, goal, task, state]
        return F.normalize(self.fuse(torch.cat(parts, dim=-1)), dim=-1)

    def pixel_cnn(self, dtype: torch.dtype = torch.float32) -> nn.Sequential:
        """A copy of the CNN for inference, in `dtype`, that reads pixels as they come.

        Its input is `(image − 127.5)` with `image` the (B, 3, H, W) uint8 pixels, cast to `dtype`:
        one pass over the image, exact in bfloat16 too (every half-integer up to 127.5 is). The
        first convolution's weights are divided by 255 to make up for it, and zero padding still
        means grey, so in float32 it computes what `cnn(image / 255 − 0.5)` does (to rounding)
        in half the time at 150² (the scaling and centring were two more passes over the batch).
        The ReLUs work in place. The copy does not follow later changes to the weights.
        """
        cnn = copy.deepcopy(self.cnn)
        if isinstance(cnn[0], AddCoords):
            cnn[0].scale = 255.0  # the coordinates pass the division by 255 unchanged
        first = cnn[1] if isinstance(cnn[0], AddCoords) else cnn[0]
        if not isinstance(first, nn.Conv2d):
            raise TypeError(f"the CNN starts with {type(first).__name__}, not a convolution")
        with torch.no_grad():
            first.weight.div_(255.0)
        for i, layer in enumerate(cnn):
            if isinstance(layer, nn.ReLU):
                cnn[i] = nn.ReLU(inplace=True)
        return cnn.to(dtype).eval().requires_grad_(False)


class MagicModel(nn.Module):
    """Encoders R, P, M and the shared head π, with the dataset statistics.

    Args:
        cfg: the network sizes.
        stats: the normalisation statistics (kept as non-persistent buffers: the state dict holds
            weights only, the statistics travel as JSON).
    """

    def __init__(self, cfg: ModelConfig, stats: Statistics) -> None:
        super().__init__()
        self.cfg = cfg
        self.normalizer = Normalizer(stats)
        h = cfg.hidden_dim
        # The privileged entries R reads (proprioception), absent unless configured.
        onboard = privileged_columns(cfg.onboard_state)
        self.register_buffer("onboard_columns", torch.tensor(onboard, dtype=torch.long), False)
        self.onboard_encoder = ImageEncoder(
            cfg.image_encoder, h, cfg.embed_dim, cfg.coord_channels, cfg.task_film, len(onboard)
        )
        self.privileged_encoder = mlp([PRIVILEGED_DIM + TASK_DIM, h, h, cfg.embed_dim])
        # the links (MORPH_DIM), or the links and the camera mount: the width the data had
        self.morph_encoder = mlp([len(stats.morph_mean), h, cfg.morph_dim])
        # k actions side by side: with k = 1 the paper's head, weights and checkpoints unchanged
        self.head = mlp([cfg.embed_dim + cfg.morph_dim, h, h, ACTION_DIM * cfg.action_chunk])
        # The auxiliary state head reads privileged entries back from (z_R, z_M): z_M because
        # the camera rides on the torso, whose length moves it. Absent unless configured, so
        # the paper's network and its checkpoints stay as they are.
        columns = privileged_columns(cfg.state_head)
        self.register_buffer("state_columns", torch.tensor(columns, dtype=torch.long), False)
        self.state_head = mlp([cfg.embed_dim + cfg.morph_dim, h, len(columns)]) if columns else None

    @property
    def device(self) -> torch.device:
        """Device of the weights."""
        return next(self.parameters()).device

    def prepare(
        self, batch: Mapping[str, torch.Tensor], pixels: bool = False
    ) -> dict[str, torch.Tensor]:
        """Move a batch to the model's device and put it in the networks' input space.

        Args:
            batch: `image` (B, H, W, 3) uint8 (optional), `goal`, `task`, `morph`, `privileged`
                (B, width) float32 and optionally `action` (B, 8) env actions, and a chunked
                dataset's `action_chunk` (B, k, 8) env actions with their `action_chunk_mask`.
            pixels: keep `image` as its uint8 pixels, (B, 3, H, W), for `encode_onboard` with a
                `pixel_cnn` copy.

        Returns:
            The same keys: `image` (B, 3, H, W) float in [0, 1] (channels-last), the low-dim inputs,
            `action` and `action_chunk` standardised (per slot), `task` and the mask as they are.
        """
        device = self.device
        out = {key: value.to(device, non_blocking=True) for key, value in batch.items()}
        norm = self.normalizer
        if "image" in out:
            image = out["image"].permute(0, 3, 1, 2)
            if not pixels:
                image = (image.float() / 255.0).contiguous(memory_format=torch.channels_last)
            out["image"] = image
        for key, standardise in (
            ("goal", norm.goal),
            ("morph", norm.morph),
            ("privileged", norm.privileged),
            ("action", norm.action),
            ("action_chunk", norm.action),
        ):
            if key in out:
                out[key] = standardise(out[key].float())
        return out

    def onboard_goal(self, inputs: Mapping[str, torch.Tensor]) -> torch.Tensor:
        """The goal as encoder R reads it: zeros (the mean pose) without `model.onboard_goal`."""
        goal = inputs["goal"]
        return goal if self.cfg.onboard_goal else torch.zeros_like(goal)

    def onboard_state(self, inputs: Mapping[str, torch.Tensor]) -> torch.Tensor | None:
        """The (B, k) prepared `privileged` entries of `model.onboard_state`, or None without."""
        if not self.cfg.onboard_state:
            return None
        columns: torch.Tensor = self.onboard_columns  # type: ignore[assignment]  # a buffer
        return inputs["privileged"][:, columns]

    def encode_onboard(
        self, inputs: Mapping[str, torch.Tensor], cnn: nn.Module | None = None
    ) -> torch.Tensor:
        """z_R (B, D) from prepared `image`, `goal`, `task` (and `privileged` when R reads some);
        with `cnn`, an `ImageEncoder.pixel_cnn` copy, from the `image` of `prepare(pixels=True)`."""
        goal, state = self.onboard_goal(inputs), self.onboard_state(inputs)
        return self.onboard_encoder(inputs["image"], goal, inputs["task"], state, cnn)

    def encode_privileged(self, inputs: Mapping[str, torch.Tensor]) -> torch.Tensor:
        """z_P (B, D) from prepared `privileged`, `task`."""
        x = torch.cat([inputs["privileged"], inputs["task"]], dim=-1)
        return F.normalize(self.privileged_encoder(x), dim=-1)

    def encode_morph(self, inputs: Mapping[str, torch.Tensor]) -> torch.Tensor:
        """z_M (B, Dm) from prepared `morph`."""
        return F.normalize(self.morph_encoder(inputs["morph"]), dim=-1)

    def policy(self, z: torch.Tensor, z_m: torch.Tensor) -> torch.Tensor:
        """π(z, z_M): (B, 8) action in the model's space (standardised xyz / finger, raw quat);
        with `model.action_chunk` > 1 the chunk's first action (slot 0, this step's)."""
        if self.cfg.action_chunk == 1:
            return self.head(torch.cat([z, z_m], dim=-1))
        return self.policy_chunk(z, z_m)[:, 0]

    def policy_chunk(self, z: torch.Tensor, z_m: torch.Tensor) -> torch.Tensor:
        """π(z, z_M) as a chunk: (B, k, 8) actions in the model's space for this step (slot 0)
        and the k − 1 next, k = `model.action_chunk` (k = 1: `policy`'s action as (B, 1, 8))."""
        return self.head(torch.cat([z, z_m], dim=-1)).unflatten(-1, (-1, ACTION_DIM))

    def predict_state(self, z: torch.Tensor, z_m: torch.Tensor) -> torch.Tensor:
        """The state head's (B, k) standardised privileged entries `model.state_head` from (z, z_M)."""
        if self.state_head is None:
            raise ConfigError("the model has no state head (model.state_head is empty)")
        return self.state_head(torch.cat([z, z_m], dim=-1))

    def state_target(self, inputs: Mapping[str, torch.Tensor]) -> torch.Tensor:
        """The (B, k) entries of the prepared `privileged` that the state head predicts."""
        columns: torch.Tensor = self.state_columns  # type: ignore[assignment]  # a buffer
        return inputs["privileged"][:, columns]

    def to_env_action(self, action: torch.Tensor) -> torch.Tensor:
        """Model-space actions (..., 8) → env actions: xyz [m], unit quaternion, finger in [0, 1];
        per action, so a chunk (B, k, 8) becomes k env actions per sample."""
        action = self.normalizer.unaction(action.float())
        xyz, quat = action[..., ACTION_XYZ], action[..., ACTION_QUAT]
        finger = action[..., ACTION_FINGER]
        return torch.cat([xyz, F.normalize(quat, dim=-1), finger.clamp(0.0, 1.0)], dim=-1)


def build_model(cfg: ModelConfig, stats: Statistics, device: torch.device | str) -> MagicModel:
    """A `MagicModel` on `device`, convolution weights in channels-last layout."""
    model = MagicModel(cfg, stats).to(device)
    return model.to(memory_format=torch.channels_last)  # type: ignore[call-overload]
