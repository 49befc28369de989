"""Occlusion augmentation of onboard images, batched in torch on the training device.

As in the paper (there with imgaug): each image is augmented with probability `prob`; an augmented
image gets either Cutout (one large square patch, filled with gray) or CoarseDropout (cells of a
coarse grid dropped to black: smaller but more frequent patches), each with probability 1/2.
Beyond the paper, `shift` > 0 first moves every image by a random whole number of pixels (DrQ's
random shift, Kostrikov et al. 2020; robomimic's and Diffusion Policy's random crop do the same).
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


def shift_images(images: torch.Tensor, pad: int, generator: torch.Generator) -> torch.Tensor:
    """Random shift (DrQ): pad each image by `pad` pixels, repeating its border, and crop it back at
    a random offset of 0 … 2·pad pixels per axis, drawn per image.

    Args:
        images: `(B, C, H, W)`.
        pad: the largest shift [px]; 0 returns `images` unchanged.
        generator: the random generator, on `images.device`.
    """
    if pad == 0:
        return images
    b, c, h, w = images.shape
    padded = F.pad(images, (pad, pad, pad, pad), mode="replicate")
    offsets = torch.randint(0, 2 * pad + 1, (b, 2), generator=generator, device=images.device)
    rows = torch.arange(h, device=images.device)[None, :] + offsets[:, :1]  # (B, H)
    cols = torch.arange(w, device=images.device)[None, :] + offsets[:, 1:]  # (B, W)
    out = padded.gather(2, rows[:, None, :, None].expand(b, c, h, w + 2 * pad))
    out = out.gather(3, cols[:, None, None, :].expand(b, c, h, w))
    return out.contiguous(memory_format=torch.channels_last)


def augment_images(
    images: torch.Tensor, cfg: AugmentConfig, generator: torch.Generator
) -> torch.Tensor:
    """Apply the occlusion augmentation.

    Args:
        images: `(B, 3, H, W)` float in [0, 1], H = W.
        cfg: the augmentation settings; `prob` = 0 returns `images` unchanged.
        generator: the random generator, on `images.device`.

    Returns:
        `(B, 3, H, W)`, a new tensor (channels-last when shifted, else the input's memory format):
        shifted by `cfg.shift` pixels at most, then occluded.
    """
    if cfg.prob == 0.0 and cfg.shift == 0:
        return images
    # the masks are drawn first, so that `shift` = 0 draws what it drew before the option existed
    cutout, dropout = occlusion_masks(
        images.shape[0], images.shape[-1], cfg, generator, images.device
    )
    shifted = shift_images(images, cfg.shift, generator)
    if cfg.prob == 0.0:
        return shifted
    out = shifted if cfg.shift else images.clone()  # a shift already made a new tensor
    return out.masked_fill_(cutout, CUTOUT_FILL).masked_fill_(dropout, DROPOUT_FILL)
