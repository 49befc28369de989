"""Fixtures of the prism tests: tiny datasets written by `prism_synthetic` (docs/dataset.md)."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path

import pytest
import torch
from prism_synthetic import write_shard

from prism import AugmentConfig, ModelConfig, PRISMConfig

IMAGE_SIZE = 32


@pytest.fixture(autouse=True)
def _one_thread() -> None:
    """The CPU is shared: train with one thread."""
    torch.set_num_threads(1)


@pytest.fixture(scope="session")
def dataset_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Two shards of 3 episodes each (T = 8, 10, 12), 32 px images, all four tasks."""
    root = tmp_path_factory.mktemp("dataset")
    write_shard(root / "shard_000.hdf5", num_episodes=3, steps=[8, 10, 12], seed=0)
    write_shard(
        root / "shard_001.hdf5", num_episodes=3, steps=[8, 10, 12], seed=1, first_episode_seed=3
    )
    return root


@pytest.fixture(scope="session")
def tiny_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One shard with one episode of 16 steps, to overfit."""
    root = tmp_path_factory.mktemp("tiny")
    write_shard(root / "shard_000.hdf5", num_episodes=1, steps=16, seed=3, task="pick")
    return root


@pytest.fixture
def make_config(tmp_path: Path) -> Callable[..., PRISMConfig]:
    """A fast config in a fresh run folder; keyword arguments override fields."""

    def make(**overrides: object) -> PRISMConfig:
        base = PRISMConfig(
            out=tmp_path / "run",
            steps=6,
            batch_size=8,
            num_workers=0,
            log_every=1,
            checkpoint_every=0,
            progress=False,
            model=ModelConfig(embed_dim=16, morph_dim=8, hidden_dim=32),
            augment=AugmentConfig(),
        )
        return dataclasses.replace(base, **overrides)  # type: ignore[arg-type]

    return make
