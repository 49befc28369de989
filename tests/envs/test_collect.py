"""Data collection: the HDF5 schema, resume after a kill, and backends that agree."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from morphgym import build_mjcf, mjcf_sha1
from morphgym.collect import CollectConfig, collect
from morphgym.dataset import FORMAT_VERSION, episode_groups, episode_seeds, shard_paths
from morphgym.env import PRIVILEGED_SIZES

SIZE = 24  # tiny images keep collection fast

PRIVILEGED = PRIVILEGED_SIZES  # the writer's table: the files must hold it


def small(out, **kwargs):
    kwargs = {
        "task": "reach",
        "episodes": 3,
        "morph": "human",
        "out": out,
        "image_size": SIZE,
        "unit_size": 2,
        **kwargs,
    }
    return CollectConfig(**kwargs)


def read_all(folder):
    """Every episode's arrays and attributes, in dataset order."""
    return [
        {
            "seed": int(g.attrs["seed"]),
            "actions": g["actions"][:],
            "image": g["obs/image"][:],
            "joints": g["obs/privileged/joints"][:],
        }
        for g in episode_groups(folder)
    ]


def test_schema_round_trip(tmp_path):
    """A collected shard follows docs/dataset.md: keys, shapes, dtypes, chunking and attributes."""
    summary = collect(small(tmp_path, task="pick", morph="random", episodes=2))
    assert summary["episodes"] == 2
    paths = shard_paths(tmp_path)
    assert paths and not list(tmp_path.glob("*.tmp"))
    with h5py.File(paths[0], "r") as f:
        assert f.attrs["format"] == "morphgym-dataset"
        assert f.attrs["format_version"] == FORMAT_VERSION
        assert f.attrs["env_id"] == "MorphPick-v0" and f.attrs["image_size"] == SIZE
        g = f["data/demo_0"]
        t = int(g.attrs["num_steps"])
        assert g["obs/image"].shape == (t, SIZE, SIZE, 3) and g["obs/image"].dtype == np.uint8
        assert g["obs/image"].chunks == (1, SIZE, SIZE, 3) and g["obs/image"].compression == "gzip"
        for key, width in {"goal": 7, "task": 4, "morph": 7}.items():
            assert g[f"obs/{key}"].shape == (t, width) and g[f"obs/{key}"].dtype == np.float32
        for key, width in PRIVILEGED.items():
            assert g[f"obs/privileged/{key}"].shape == (t, width)
        assert g["actions"].shape == (t, 8) and g["actions"].dtype == np.float32
        assert g["qpos"].dtype == np.float64 and g["qpos"].shape[0] == t
        assert g.attrs["task"] == "pick" and bool(g.attrs["success"])
        morph = g.attrs["morph"]
        np.testing.assert_allclose(g["obs/morph"][0], morph, atol=1e-6)
        assert g.attrs["mjcf_sha1"] == mjcf_sha1(morph, "pick")
        assert len(build_mjcf(morph, "pick")) > 1000
        np.testing.assert_allclose(np.linalg.norm(g["actions"][:, 3:7], axis=1), 1.0, atol=1e-5)
    stored = json.loads((tmp_path / "summary.json").read_text())
    assert stored["episodes"] == 2 and stored["attempts"] >= 2


def test_rerun_resumes_without_repeating(tmp_path):
    """A rerun with a larger N adds episodes and never repeats a seed."""
    collect(small(tmp_path, episodes=2))
    first = episode_seeds(tmp_path)
    collect(small(tmp_path, episodes=5))
    seeds = episode_seeds(tmp_path)
    assert len(seeds) == 5 and len(set(seeds)) == 5 and seeds[:2] == first


def test_rerun_past_a_trimmed_unit_recollects_it(tmp_path):
    """N = 3 trims the second unit of 2 attempts to 1 episode; a rerun with N = 5 gets that unit's
    dropped episode back: the same 5 episodes as a fresh N = 5 run, and the summary counts what is
    on disk."""
    collect(small(tmp_path / "a", episodes=3))
    summary = collect(small(tmp_path / "a", episodes=5))
    collect(small(tmp_path / "b", episodes=5))
    assert episode_seeds(tmp_path / "a") == episode_seeds(tmp_path / "b")
    assert summary["episodes"] == len(episode_seeds(tmp_path / "a")) == 5
    assert collect(small(tmp_path / "a", episodes=5))["episodes"] == 5  # and a rerun is a no-op


def test_settings_mismatch_is_refused(tmp_path):
    """Collecting into a folder made with other settings is a clear error."""
    collect(small(tmp_path, episodes=1))
    with pytest.raises(ValueError, match="holds a dataset collected with"):
        collect(small(tmp_path, episodes=1, seed=100))


def test_folder_of_an_older_format_is_refused(tmp_path):
    """Resuming into a folder whose shards are of dataset format 1 (no ee_cmd) names the version
    and what to do, instead of mixing formats."""
    collect(small(tmp_path, episodes=1))
    shard = shard_paths(tmp_path)[0]
    with h5py.File(shard, "a") as f:
        f.attrs["format_version"] = 1
    with pytest.raises(ValueError, match=r"format_version \[1\].*writes version 3.*another --out"):
        collect(small(tmp_path, episodes=2))


def test_bad_morph_spec():
    """A --morph that is neither random, human nor JSON names what is expected."""
    with pytest.raises(ValueError, match="not 'random', 'human' or JSON"):
        CollectConfig(morph="tall")
    with pytest.raises(ValueError, match="bicep delta"):
        CollectConfig(morph='{"bicep": 2.0}')


def test_out_given_as_str_is_a_path():
    """Python callers may pass the dataset folder as a str."""
    assert CollectConfig(out="runs/x").out == Path("runs/x")


@pytest.mark.slow
def test_killed_collection_resumes_to_exactly_n(tmp_path):
    """SIGKILL mid-run, then the same command: exactly N valid episodes, as an uninterrupted run."""
    args = [
        sys.executable,
        "-m",
        "optimize.app.cli",
        "collect",
        "--task",
        "reach",
        "--episodes",
        "8",
        "--morph",
        "human",
        "--image-size",
        str(SIZE),
        "--unit-size",
        "2",
    ]
    killed = tmp_path / "killed"
    proc = subprocess.Popen(
        [*args, "--out", str(killed)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    deadline = time.time() + 300
    while time.time() < deadline and len(shard_paths(killed)) < 2:
        time.sleep(0.2)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    partial = len(shard_paths(killed))
    assert 2 <= partial and not (killed / "summary.json").exists()
    subprocess.run([*args, "--out", str(killed)], check=True, capture_output=True)
    clean = tmp_path / "clean"
    subprocess.run([*args, "--out", str(clean)], check=True, capture_output=True)
    resumed, reference = read_all(killed), read_all(clean)
    assert len(resumed) == 8 and not list(killed.glob("*.tmp"))
    assert [e["seed"] for e in resumed] == [e["seed"] for e in reference]
    for a, b in zip(resumed, reference):
        np.testing.assert_array_equal(a["actions"], b["actions"])
        np.testing.assert_array_equal(a["image"], b["image"])


@pytest.mark.slow
def test_process_and_ray_backends_agree(tmp_path):
    """Two process workers and a local Ray give the same episodes as one worker."""
    serial = small(tmp_path / "serial", morph="random", task="pick", episodes=3)
    collect(serial)
    collect(small(tmp_path / "pool", morph="random", task="pick", episodes=3, workers=2))
    import ray

    try:
        collect(
            small(
                tmp_path / "ray", morph="random", task="pick", episodes=3, workers=2, backend="ray"
            )
        )
    finally:
        ray.shutdown()  # collect started a local Ray; leave none behind for other tests
    reference = read_all(tmp_path / "serial")
    assert len(reference) == 3
    for other in ("pool", "ray"):
        episodes = read_all(tmp_path / other)
        assert [e["seed"] for e in episodes] == [e["seed"] for e in reference], other
        for a, b in zip(episodes, reference):
            np.testing.assert_array_equal(a["actions"], b["actions"])
            np.testing.assert_array_equal(a["joints"], b["joints"])
            np.testing.assert_array_equal(a["image"], b["image"])


def test_dart_records_clean_labels_and_the_noisy_actions_it_executed(tmp_path):
    """With noise the label is the expert's clean action and `executed_actions` carries the noise."""
    cfg = small(tmp_path / "dart", episodes=2, noise_xyz=0.005, noise_rot=0.03, kick_prob=0.1)
    collect(cfg)
    assert json.loads((tmp_path / "dart" / "collect.json").read_text())["noise_xyz"] == 0.005
    with h5py.File(shard_paths(tmp_path / "dart")[0], "r") as f:
        g = f["data"]["demo_0"]
        labels, executed = g["actions"][:], g["executed_actions"][:]
        assert g.attrs["source"] == "expert+noise" and g.attrs["success"]
    assert np.abs(labels[:, :3]).max() <= 0.03 + 1e-6  # the expert's step bound: clean labels
    xyz_noise = executed[:, :3] - labels[:, :3]
    assert 0.002 < xyz_noise.std() < 0.012
    np.testing.assert_allclose(np.linalg.norm(executed[:, 3:7], axis=1), 1.0, atol=1e-5)
    assert not np.allclose(executed[:, 3:7], labels[:, 3:7])
    clean = small(tmp_path / "clean", episodes=1)
    assert "noise_xyz" not in clean.dataset_key()  # noise-free folders keep their key
    assert "hold_steps" not in clean.dataset_key()
    # place's success gained a hold: a place folder collected before it is refused, not extended
    place = small(tmp_path / "place", task="place")
    assert place.dataset_key()["hold_steps"] == 10
    (tmp_path / "place").mkdir()
    old_key = {k: v for k, v in place.dataset_key().items() if k != "hold_steps"}
    (tmp_path / "place" / "collect.json").write_text(json.dumps(old_key))
    with pytest.raises(Exception, match="holds a dataset collected with"):
        collect(place)
    with pytest.raises(Exception, match="kick_prob"):
        small(tmp_path / "bad", kick_prob=1.5)


def test_place_insert_tolerance_is_an_option_of_the_folder(tmp_path):
    """``insert_tol`` joins place's key only when it is not the expert's default, so folders of
    before keep theirs; the expert it builds releases at that distance; other tasks refuse it."""
    from morphgym.collect import _env_and_expert
    from morphgym.experts.place import INSERT_TOL, RELEASE_EARLY

    default = small(tmp_path / "a", task="place")
    assert "insert_tol" not in default.dataset_key()
    assert small(tmp_path / "b", task="place", insert_tol=INSERT_TOL).dataset_key() == (
        default.dataset_key()
    )
    early = small(tmp_path / "c", task="place", insert_tol=RELEASE_EARLY)
    assert early.dataset_key()["insert_tol"] == RELEASE_EARLY == 0.03
    _, expert = _env_and_expert("place", "human", SIZE, "fast", RELEASE_EARLY)
    expert.env.reset(seed=0)
    expert.reset()
    (insert,) = [w for w in expert.plan if w.name == "insert"]
    assert insert.tol == RELEASE_EARLY and INSERT_TOL == 0.012
    # a folder of the early release is refused by a default collection into it
    (tmp_path / "c").mkdir()
    (tmp_path / "c" / "collect.json").write_text(json.dumps(early.dataset_key()))
    with pytest.raises(Exception, match="holds a dataset collected with"):
        collect(small(tmp_path / "c", task="place"))
    with pytest.raises(Exception, match=r"insert_tol=0\.03 is the place expert"):
        small(tmp_path / "d", insert_tol=0.03)
