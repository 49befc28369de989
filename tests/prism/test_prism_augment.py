"""The batched occlusion augmentation (Cutout / CoarseDropout)."""

from __future__ import annotations

import pytest
import torch

from prism import AugmentConfig, ConfigError, augment_images
from prism.augment import CUTOUT_FILL, occlusion_masks, shift_images


def images(batch: int = 64, size: int = 40) -> torch.Tensor:
    return torch.full((batch, 3, size, size), 0.8)


def test_prob_zero_leaves_images_untouched() -> None:
    """prob = 0 turns the augmentation off."""
    x = images()
    assert augment_images(x, AugmentConfig(prob=0.0), torch.Generator().manual_seed(0)) is x


def test_prob_one_occludes_every_image_with_one_kind() -> None:
    """prob = 1: every image gets Cutout (gray) or CoarseDropout (black), never both."""
    cfg = AugmentConfig(prob=1.0, dropout_p=0.3)
    out = augment_images(images(), cfg, torch.Generator().manual_seed(0))
    gray = (out == CUTOUT_FILL).flatten(1).any(1)
    black = (out == 0.0).flatten(1).any(1)
    assert bool((gray | black).all()) and not bool((gray & black).any())
    assert 10 < int(gray.sum()) < 54  # about half each


def test_about_half_of_the_images_are_augmented() -> None:
    """prob = 0.5 (paper) alters about half of a large batch."""
    out = augment_images(
        images(1000), AugmentConfig(dropout_p=0.3), torch.Generator().manual_seed(1)
    )
    changed = (out != 0.8).flatten(1).any(1).float().mean().item()
    assert 0.42 < changed < 0.58


def test_cutout_is_one_square_of_the_configured_side() -> None:
    """A Cutout patch fully inside the image is side × side pixels (0.25 · 40 = 10)."""
    cfg = AugmentConfig(prob=1.0, cutout_size=0.25)
    cutout, _ = occlusion_masks(400, 40, cfg, torch.Generator().manual_seed(2), torch.device("cpu"))
    areas = cutout.flatten(1).sum(1)
    assert int(areas.max()) == 100
    rows = cutout.any(dim=3).sum(dim=(1, 2))
    assert int(rows.max()) == 10


def test_coarse_dropout_drops_grid_cells() -> None:
    """CoarseDropout drops whole 4 × 4 cells of a 40 px image (dropout_size = 0.1)."""
    cfg = AugmentConfig(prob=1.0, dropout_p=0.5, dropout_size=0.1)
    _, dropout = occlusion_masks(64, 40, cfg, torch.Generator().manual_seed(3), torch.device("cpu"))
    cells = dropout[:, 0].reshape(64, 10, 4, 10, 4)
    assert bool((cells.all(dim=(2, 4)) == cells.any(dim=(2, 4))).all())  # cells drop whole
    assert bool(dropout.any())


def test_same_generator_seed_same_masks() -> None:
    """The augmentation is a function of the generator's seed (resume depends on it)."""
    cfg = AugmentConfig(prob=1.0)
    a = augment_images(images(), cfg, torch.Generator().manual_seed(7))
    b = augment_images(images(), cfg, torch.Generator().manual_seed(7))
    c = augment_images(images(), cfg, torch.Generator().manual_seed(8))
    assert torch.equal(a, b) and not torch.equal(a, c)


def test_keeps_the_channels_last_layout() -> None:
    """Augmented images stay channels-last (the CNN's fast layout on CPU)."""
    x = images().contiguous(memory_format=torch.channels_last)
    out = augment_images(x, AugmentConfig(prob=1.0), torch.Generator().manual_seed(0))
    assert out.is_contiguous(memory_format=torch.channels_last)


def test_random_shift_moves_each_image_by_whole_pixels() -> None:
    """`shift` = 3: each image is its input moved by a drawn (dy, dx) in −3 … 3 px (the border
    repeated into the gap), the offsets differ between images, and the layout stays channels-last."""
    x = torch.rand(32, 3, 16, 16).contiguous(memory_format=torch.channels_last)
    out = shift_images(x, 3, torch.Generator().manual_seed(0))
    assert out.shape == x.shape and out.is_contiguous(memory_format=torch.channels_last)
    padded = torch.nn.functional.pad(x, (3, 3, 3, 3), mode="replicate")
    found = []
    for i in range(32):
        hits = [
            (dy, dx)
            for dy in range(7)
            for dx in range(7)
            if torch.equal(out[i], padded[i, :, dy : dy + 16, dx : dx + 16])
        ]
        assert len(hits) == 1, f"image {i} is no shifted copy of its input"
        found.append(hits[0])
    assert len(set(found)) > 10  # drawn per image
    assert shift_images(x, 0, torch.Generator()) is x


def test_shift_zero_draws_the_occlusion_it_drew_before() -> None:
    """With `shift` = 0 the occlusion is what the masks alone give (a run made before the option
    resumes the same), and `prob` = 0 with a shift only shifts."""
    cfg = AugmentConfig(prob=1.0)
    x = torch.rand(8, 3, 20, 20)
    cutout, dropout = occlusion_masks(8, 20, cfg, torch.Generator().manual_seed(3), x.device)
    expected = x.clone().masked_fill_(cutout, CUTOUT_FILL).masked_fill_(dropout, 0.0)
    assert torch.equal(augment_images(x, cfg, torch.Generator().manual_seed(3)), expected)
    only_shift = augment_images(x, AugmentConfig(prob=0.0, shift=2), torch.Generator())
    assert not torch.equal(only_shift, x) and not bool((only_shift == CUTOUT_FILL).any())


def test_shift_and_occlusion_leave_the_input_alone() -> None:
    """With both, the output is the shifted image occluded by the masks drawn first, and the
    caller's batch is not written to (the occlusion fills the shift's own copy)."""
    cfg = AugmentConfig(prob=1.0, shift=2)
    x = torch.rand(8, 3, 20, 20)
    before = x.clone()
    out = augment_images(x, cfg, torch.Generator().manual_seed(4))
    generator = torch.Generator().manual_seed(4)
    cutout, dropout = occlusion_masks(8, 20, cfg, generator, x.device)
    expected = shift_images(x, 2, generator).masked_fill_(cutout, CUTOUT_FILL)
    assert torch.equal(out, expected.masked_fill_(dropout, 0.0)) and torch.equal(x, before)


def test_bad_shift_is_named() -> None:
    """A negative or fractional shift names the value."""
    for bad in (-1, 2.5):
        with pytest.raises(ConfigError, match=rf"augment.shift={bad!r} must be an integer >= 0"):
            AugmentConfig(shift=bad)  # type: ignore[arg-type]
