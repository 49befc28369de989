"""The dataset reader against docs/dataset.md, the statistics, and the step sampler."""

from __future__ import annotations

import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch
from prism_synthetic import write_shard

from prism import ConfigError, DatasetError, PrismDataset, StepBatchSampler
from prism.data import hold_frames
from prism.schema import PRIVILEGED_KEYS


def test_reads_every_step_of_every_shard(dataset_dir: Path) -> None:
    """Two shards of 8 + 10 + 12 steps give 60 samples in 6 episodes."""
    dataset = PrismDataset(dataset_dir)
    assert (len(dataset), dataset.num_episodes, dataset.image_size) == (60, 6, 32)
    assert [p.name for p in dataset.files] == ["shard_000.hdf5", "shard_001.hdf5"]


def test_sample_matches_the_file(dataset_dir: Path) -> None:
    """Sample 8 + 10 + 3 is step 3 of demo_2 of the first shard, privileged in schema order."""
    sample = PrismDataset(dataset_dir)[21]
    with h5py.File(dataset_dir / "shard_000.hdf5") as f:
        episode = f["data/demo_2"]
        np.testing.assert_array_equal(sample["image"], episode["obs/image"][3])
        np.testing.assert_array_equal(sample["action"], episode["actions"][3])
        np.testing.assert_array_equal(sample["morph"], episode["obs/morph"][3])
        privileged = np.concatenate([episode[f"obs/privileged/{k}"][3] for k in PRIVILEGED_KEYS])
    np.testing.assert_array_equal(sample["privileged"], privileged)
    assert sample["privileged"].shape == (42,) and sample["image"].dtype == np.uint8


def test_batch_indexing_equals_single_indexing(dataset_dir: Path) -> None:
    """dataset[[i, j]] stacks dataset[i] and dataset[j]."""
    dataset = PrismDataset(dataset_dir)
    batch = dataset[[59, 0, 33]]
    for row, i in enumerate([59, 0, 33]):
        for key, value in dataset[i].items():
            np.testing.assert_array_equal(batch[key][row], value)


def test_image_cache_gives_the_same_samples(dataset_dir: Path) -> None:
    """cache_images=True serves the same arrays from memory."""
    on_disk, cached = PrismDataset(dataset_dir), PrismDataset(dataset_dir, cache_images=True)
    indices = np.arange(0, 60, 7)
    np.testing.assert_array_equal(on_disk[indices]["image"], cached[indices]["image"])


def test_workers_open_their_own_files(dataset_dir: Path) -> None:
    """Two forked workers, after the parent has opened the files, read the same batches."""
    dataset = PrismDataset(dataset_dir)
    expected = [dataset[idx]["image"] for idx in StepBatchSampler(60, 8, 0, 0, 6)]
    loader = torch.utils.data.DataLoader(
        dataset, batch_size=None, sampler=StepBatchSampler(60, 8, 0, 0, 6), num_workers=2
    )
    got = [batch["image"].numpy() for batch in loader]
    assert len(got) == 6
    for a, b in zip(expected, got, strict=True):
        np.testing.assert_array_equal(a, b)


def test_skips_tmp_files_and_other_suffixes(dataset_dir: Path, tmp_path: Path) -> None:
    """A *.tmp left by a killed writer and other files are ignored."""
    shutil.copytree(dataset_dir, tmp_path / "d")
    (tmp_path / "d" / "shard_009.hdf5.tmp").write_bytes(b"partial")
    (tmp_path / "d" / "notes.txt").write_text("hi")
    assert len(PrismDataset(tmp_path / "d")) == 60


def test_skips_failed_episodes(tmp_path: Path) -> None:
    """An episode with success = False is left out unless asked for."""
    path = write_shard(tmp_path / "s.hdf5", num_episodes=2, steps=5)
    with h5py.File(path, "a") as f:
        f["data/demo_0"].attrs["success"] = False
    assert len(PrismDataset(path)) == 5
    assert len(PrismDataset(path, successful_only=False)) == 10


def test_load_images_false_returns_no_image(dataset_dir: Path) -> None:
    """Without images a sample holds the low-dim arrays only."""
    assert "image" not in PrismDataset(dataset_dir, load_images=False)[0]


def test_statistics(tmp_path: Path) -> None:
    """Means and spreads of the data; quaternion left alone; a constant feature only centred."""
    path = write_shard(tmp_path / "s.hdf5", num_episodes=2, steps=20, morph=[0.1] * 7)
    dataset = PrismDataset(path)
    stats = dataset.statistics()
    actions = dataset.lowdim["action"]
    np.testing.assert_allclose(stats.action_mean[:3], actions[:, :3].mean(0), atol=1e-6)
    np.testing.assert_allclose(stats.action_std[7], actions[:, 7].std(), atol=1e-6)
    assert stats.action_mean[3:7] == (0.0,) * 4 and stats.action_std[3:7] == (1.0,) * 4
    np.testing.assert_allclose(stats.morph_mean, [0.1] * 7, atol=1e-6)
    assert stats.morph_std == (1.0,) * 7  # fixed design: zero spread → only centred
    assert (stats.num_samples, stats.image_size) == (40, 32)


def test_sampler_batches_do_not_depend_on_the_start() -> None:
    """Step k's batch is the same in a run started at 0 and one resumed at k."""
    full = list(StepBatchSampler(10, 4, seed=5, start=0, stop=8))
    resumed = list(StepBatchSampler(10, 4, seed=5, start=3, stop=8))
    assert len(resumed) == 5
    for a, b in zip(full[3:], resumed, strict=True):
        np.testing.assert_array_equal(a, b)


def test_sampler_visits_every_sample_once_per_epoch() -> None:
    """Five batches of 4 over 10 samples are two permutations of range(10)."""
    stream = np.concatenate(list(StepBatchSampler(10, 4, seed=0, start=0, stop=5)))
    assert sorted(stream[:10]) == list(range(10)) and sorted(stream[10:]) == list(range(10))
    assert not np.array_equal(stream[:10], stream[10:])


# --- bad folders and files ---------------------------------------------------------------------


def _edit(path: Path, edit) -> Path:  # type: ignore[no-untyped-def]
    with h5py.File(path, "a") as f:
        edit(f)
    return path


def test_missing_folder(tmp_path: Path) -> None:
    """A path that does not exist is named."""
    with pytest.raises(DatasetError, match="does not exist"):
        PrismDataset(tmp_path / "nope")


def test_empty_folder(tmp_path: Path) -> None:
    """A folder without shards says so."""
    with pytest.raises(DatasetError, match=r"no \*\.hdf5"):
        PrismDataset(tmp_path)


def test_not_hdf5(tmp_path: Path) -> None:
    """A .hdf5 file that is not HDF5 is named."""
    (tmp_path / "bad.hdf5").write_bytes(b"not hdf5 at all")
    with pytest.raises(DatasetError, match="not a readable HDF5 file"):
        PrismDataset(tmp_path)


def test_foreign_format(tmp_path: Path) -> None:
    """A file of another format names its format and the expected one."""
    path = _edit(write_shard(tmp_path / "s.hdf5"), lambda f: f.attrs.__setitem__("format", "x"))
    with pytest.raises(DatasetError, match="'x', expected 'morphgym-dataset'"):
        PrismDataset(path)


def test_unsupported_version(tmp_path: Path) -> None:
    """format_version 1 (before ee_cmd) is refused, naming the supported version."""
    path = _edit(
        write_shard(tmp_path / "s.hdf5"), lambda f: f.attrs.__setitem__("format_version", 1)
    )
    with pytest.raises(DatasetError, match=r"format_version 1 is not supported.*version 2"):
        PrismDataset(path)


def test_missing_dataset(tmp_path: Path) -> None:
    """A missing privileged key names the episode and the dataset."""
    path = _edit(
        write_shard(tmp_path / "s.hdf5"), lambda f: f.__delitem__("data/demo_1/obs/privileged/ee")
    )
    with pytest.raises(DatasetError, match=r"demo_1.*'obs/privileged/ee' is missing"):
        PrismDataset(path)


def test_wrong_width(tmp_path: Path) -> None:
    """An action of width 7 names the shapes."""

    def edit(f: h5py.File) -> None:
        del f["data/demo_0/actions"]
        f["data/demo_0"].create_dataset("actions", data=np.zeros((10, 7), np.float32))

    path = _edit(write_shard(tmp_path / "s.hdf5"), edit)
    with pytest.raises(DatasetError, match=r"action has shape \(10, 7\), expected \(10, 8\)"):
        PrismDataset(path)


def test_num_steps_mismatch(tmp_path: Path) -> None:
    """num_steps that disagrees with the arrays is an error."""
    path = _edit(
        write_shard(tmp_path / "s.hdf5"),
        lambda f: f["data/demo_0"].attrs.__setitem__("num_steps", 11),
    )
    with pytest.raises(DatasetError, match="num_steps = 11"):
        PrismDataset(path)


def test_image_size_mismatch_between_shards(tmp_path: Path) -> None:
    """Shards with different image sizes are refused."""
    write_shard(tmp_path / "a.hdf5", image_size=32)
    write_shard(tmp_path / "b.hdf5", image_size=16)
    with pytest.raises(DatasetError, match="image_size 16 differs from 32"):
        PrismDataset(tmp_path)


def test_hold_frames_are_the_still_actions() -> None:
    """A frame is a hold when its action moves < 1 mm and turns < 1°; 2 mm or 2° is not."""
    still, moving, turning = np.zeros(8), np.zeros(8), np.zeros(8)
    still[3] = moving[3] = 1.0
    moving[0] = 0.002
    angle = np.deg2rad(2.0)
    turning[3], turning[6] = np.cos(angle / 2), np.sin(angle / 2)
    assert hold_frames(np.stack([still, moving, turning])).tolist() == [True, False, False]


def test_weighted_sampler_follows_the_weights_and_the_step() -> None:
    """Weights 0 are never drawn, weight 3 three times as often as 1, and step k's batch is fixed."""
    weights = np.array([0.0, 1.0, 3.0])
    draws = np.concatenate(list(StepBatchSampler(3, 400, 7, 0, 10, weights=weights)))
    counts = np.bincount(draws, minlength=3)
    assert counts[0] == 0 and 2.6 < counts[2] / counts[1] < 3.4
    later = list(StepBatchSampler(3, 400, 7, 4, 10, weights=weights))
    np.testing.assert_array_equal(later[0], list(StepBatchSampler(3, 400, 7, 0, 10, weights))[4])
    with pytest.raises(ConfigError, match="weights"):
        StepBatchSampler(3, 4, 0, 0, 1, weights=np.zeros(3))
