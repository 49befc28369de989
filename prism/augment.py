"""Occlusion augmentation of onboard images, batched in torch on the training device.

As in the paper (there with imgaug): each image is augmented with probability `prob`; an augmented
image gets either Cutout (one large square patch, filled with gray) or CoarseDropout (cells of a
coarse grid dropped to black: smaller but more frequent patches), each with probability 1/2.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from prism.config import AugmentConfig

CUTOUT_FILL = 0.5  # gray, on images in [0, 1]
DROPOUT_FILL = 0.0  # black


def occlusion_masks(
    batch: int,
    size: int,
    cfg: AugmentConfig,
    generator: torch.Generator,
    device: torch.device,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Random Cutout and CoarseDropout masks for `batch` images of `size` × `size` pixels.

    Returns:
        `(cutout, dropout)`, each `(B, 1, H, W)` bool; an image has pixels set in at most one.
    """

    def uniform(*shape: int) -> torch.Tensor:
        return torch.rand(shape, generator=generator, device=device)

    augmented = uniform(batch) < cfg.prob  # (B,)
    use_cutout = augmented & (uniform(batch) < 0.5)
    use_dropout = augmented & ~use_cutout

    side = max(1, round(cfg.cutout_size * size))
    centre = uniform(batch, 2) * size  # (B, 2) row, col [px]; the patch may hang over the edge
    grid = torch.arange(size, device=device, dtype=torch.float32) + 0.5
    rows = (grid[None, :] - centre[:, 0:1]).abs() < side / 2  # (B, H)
    cols = (grid[None, :] - centre[:, 1:2]).abs() < side / 2  # (B, W)
    cutout = rows[:, :, None] & cols[:, None, :] & use_cutout[:, None, None]  # (B, H, W)

    cells = max(1, round(size / max(1.0, cfg.dropout_size * size)))
    coarse = (uniform(batch, 1, cells, cells) < cfg.dropout_p).float()  # (B, 1, g, g)
    dropout = F.interpolate(coarse, size=(size, size), mode="nearest") > 0.5  # (B, 1, H, W)
    dropout = dropout & use_dropout[:, None, None, None]
    return cutout[:, None], dropout


def augment_images(
    images: torch.Tensor, cfg: AugmentConfig, generator: torch.Generator
) -> torch.Tensor:
    """Apply the occlusion augmentation.

    Args:
        images: `(B, 3, H, W)` float in [0, 1], H = W.
        cfg: the augmentation settings; `prob` = 0 returns `images` unchanged.
        generator: the random generator, on `images.device`.

    Returns:
        `(B, 3, H, W)`, a new tensor with the same memory format.
    """
    if cfg.prob == 0.0:
        return images
    cutout, dropout = occlusion_masks(
        images.shape[0], images.shape[-1], cfg, generator, images.device
    )
    return images.clone().masked_fill_(cutout, CUTOUT_FILL).masked_fill_(dropout, DROPOUT_FILL)
