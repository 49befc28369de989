"""A dataset that will not fit into memory is refused before it is read (`prism.data.check_memory`).

The limit is injected through `PRISM_MEMORY_AVAILABLE`, the variable a user sets to override the
machine's figure; the datasets are the fixtures' real HDF5 shards (2 shards, T = 8, 10, 12 each:
60 samples of 32² images).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest

from prism import ConfigError, DatasetError, PRISMConfig, PrismDataset, Trainer
from prism.data import MEMORY_ENV, available_memory, memory_needed

SAMPLES = 60  # the dataset_dir fixture: 2 × (8 + 10 + 12) steps
NEEDED = SAMPLES * 960  # 272 B arrays + 16 B index + 672 B statistics a sample


def test_memory_needed_per_sample() -> None:
    """60 samples need 57,600 bytes, and a cached 32² image adds 3,072 bytes a sample."""
    assert memory_needed(SAMPLES) == NEEDED == 57_600
    assert memory_needed(SAMPLES, 32, cache_images=True) == NEEDED + SAMPLES * 3 * 32 * 32


def test_refused_below_the_need(dataset_dir: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """One byte short: the error names the dataset, both figures and what to do."""
    monkeypatch.setenv(MEMORY_ENV, str(NEEDED - 1))
    with pytest.raises(DatasetError) as info:
        PrismDataset(dataset_dir)
    message = str(info.value)
    assert str(dataset_dir) in message
    assert "60 samples need 56.2 KiB (57,600 bytes)" in message
    assert "56.2 KiB (57,599 bytes) are available" in message
    assert "fewer shards" in message and "more memory" in message


def test_loads_at_the_need(dataset_dir: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Exactly the bytes needed: the dataset loads."""
    monkeypatch.setenv(MEMORY_ENV, str(NEEDED))
    assert len(PrismDataset(dataset_dir)) == SAMPLES


def test_cached_images_count(dataset_dir: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """With cache_images the images count too, and the error says to train without it."""
    monkeypatch.setenv(MEMORY_ENV, str(NEEDED))
    with pytest.raises(DatasetError, match="train without cache_images"):
        PrismDataset(dataset_dir, cache_images=True)


def test_every_local_process_counts(dataset_dir: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Under torchrun with 2 processes on the machine, each holds a copy: twice the need."""
    for name, value in {"WORLD_SIZE": "2", "RANK": "0", "LOCAL_WORLD_SIZE": "2"}.items():
        monkeypatch.setenv(name, value)
    monkeypatch.setenv(MEMORY_ENV, str(2 * NEEDED - 1))
    with pytest.raises(DatasetError, match="2 processes on this machine"):
        PrismDataset(dataset_dir)


def test_training_refused_before_it_starts(
    dataset_dir: Path, make_config: Callable[..., PRISMConfig], monkeypatch: pytest.MonkeyPatch
) -> None:
    """Trainer.fit on a folder too large for memory fails before it makes the run folder."""
    cfg = make_config()
    monkeypatch.setenv(MEMORY_ENV, "1000")
    with pytest.raises(DatasetError, match="1,000 bytes"):
        Trainer(cfg).fit(dataset_dir)
    assert not cfg.out.exists()


def test_bad_limit_is_named(monkeypatch: pytest.MonkeyPatch) -> None:
    """A limit that is no whole number of bytes is a ConfigError naming it."""
    monkeypatch.setenv(MEMORY_ENV, "8G")
    with pytest.raises(ConfigError, match="PRISM_MEMORY_AVAILABLE='8G'"):
        available_memory()


def test_machine_figure(monkeypatch: pytest.MonkeyPatch) -> None:
    """Without the variable this Linux machine reports a positive number of bytes."""
    monkeypatch.delenv(MEMORY_ENV, raising=False)
    available = available_memory()
    assert available is not None and available > 0
