"""magic export of a `magic collect --camera-design` dataset: both formats keep the (10,) design,
the links and the camera mount, with its names; a folder mixing design widths is refused."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from morphgym.collect import CollectConfig, collect
from morphgym.constants import CAMERA_PARAMS
from morphgym.dataset import episode_groups, read_observations, shard_paths
from morphgym.env import MorphEnv
from morphgym.errors import ExportError
from morphgym.export.lerobot import export_lerobot
from morphgym.export.minari import export_minari
from morphgym.morphology import DESIGN_VARIABLES

SIZE = 16  # tiny images keep collection fast
DOCTOR = Path(sys.executable).with_name("lerobot-doctor")


def _collect(out: Path, camera_design: bool) -> Path:
    cfg = CollectConfig(
        task="reach", episodes=2, unit_size=2, image_size=SIZE, out=out, camera_design=camera_design
    )
    assert collect(cfg)["episodes"] == 2
    return out


@pytest.fixture(scope="module")
def cameras(tmp_path_factory):
    """Two reach episodes whose random designs move the camera too (one shard)."""
    return _collect(tmp_path_factory.mktemp("cameras"), camera_design=True)


@pytest.fixture(scope="module")
def episodes(cameras):
    """The source's episodes: seed, design (10,) and T + 1 observations, in dataset order."""
    return [
        {
            "seed": int(g.attrs["seed"]),
            "morph": g.attrs["morph"][()],
            "obs": read_observations(g, final=True),
        }
        for g in episode_groups(cameras)
    ]


def test_the_source_moves_the_camera(episodes):
    """The fixture is what the exports must carry: each episode's own mount, off today's."""
    mounts = {tuple(ep["morph"][7:]) for ep in episodes}
    assert len(mounts) == 2 and all(any(m) for m in mounts)


def test_lerobot_export_names_and_carries_the_camera_mount(cameras, episodes, tmp_path):
    """observation.morphology is (10,) named by the shard's design_variables; its frames equal
    obs/morph, mount included; the stats are 10 wide and lerobot-doctor passes."""
    import pyarrow.parquet as pq

    out = export_lerobot(cameras, tmp_path / "lr")
    info = json.loads((out / "meta" / "info.json").read_text())
    assert info["features"]["observation.morphology"] == {
        "dtype": "float32",
        "shape": [10],
        "names": list(DESIGN_VARIABLES),
    }
    assert info["features"]["observation.morphology"]["names"][7:] == list(CAMERA_PARAMS)
    data = pq.read_table(out / "data" / "chunk-000" / "file-000.parquet").to_pydict()
    morph = np.array(data["observation.morphology"], np.float32)  # (N, 10)
    source = np.concatenate([ep["obs"]["morph"][:-1] for ep in episodes])  # before each action
    np.testing.assert_array_equal(morph, source)
    stats = json.loads((out / "meta" / "stats.json").read_text())["observation.morphology"]
    np.testing.assert_allclose(stats["max"], source.max(axis=0), rtol=1e-6)
    result = subprocess.run(
        [str(DOCTOR), "check", str(out), "--ci"], capture_output=True, text=True, timeout=300
    )
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-2000:]


@pytest.mark.parametrize("data_format", ["hdf5", "arrow"])
def test_minari_export_names_and_carries_the_camera_mount(
    cameras, episodes, data_format, tmp_path, monkeypatch
):
    """The morph observation is (10,) and equals the source's; each episode's metadata names the
    design variables beside its design; recover_environment() makes a camera-design env that
    resets to an episode's first image and mount."""
    import minari

    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    export_minari(cameras, "morphgym/cameras-v0", data_format=data_format)
    dataset = minari.load_dataset("morphgym/cameras-v0")
    assert dataset.observation_space["morph"].shape == (10,)
    metadata = list(dataset.storage.get_episode_metadata([0, 1]))
    for ep, got, meta in zip(episodes, dataset.iterate_episodes(), metadata):
        np.testing.assert_array_equal(got.observations["morph"], ep["obs"]["morph"])
        assert list(meta["design_variables"]) == list(DESIGN_VARIABLES)
        np.testing.assert_array_equal(meta["morph"], ep["morph"])
    env = dataset.recover_environment()
    try:
        assert isinstance(env.unwrapped, MorphEnv) and env.unwrapped.camera_design
        obs, _ = env.reset(seed=episodes[1]["seed"])
        np.testing.assert_array_equal(obs["image"], episodes[1]["obs"]["image"][0])
        np.testing.assert_allclose(obs["morph"], episodes[1]["morph"], atol=1e-6)
    finally:
        env.close()


def test_a_folder_mixing_design_widths_is_refused(cameras, tmp_path, monkeypatch):
    """A shard of link designs beside one with the camera mount: both exports refuse the folder,
    naming the shard and both widths, before writing anything."""
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    links = _collect(tmp_path / "links", camera_design=False)
    mixed = tmp_path / "mixed"
    mixed.mkdir()
    shutil.copy(shard_paths(cameras)[0], mixed / "shard-00000.hdf5")
    shutil.copy(shard_paths(links)[0], mixed / "shard-00001.hdf5")
    message = r"shard-00001\.hdf5: a design of 7 entries where shard-00000\.hdf5 has 10"
    with pytest.raises(ExportError, match=message):
        export_lerobot(mixed, tmp_path / "lr")
    with pytest.raises(ExportError, match=message):
        export_minari(mixed, "mixed-v0")
    assert not (tmp_path / "lr").exists() and not (tmp_path / "minari" / "mixed-v0").exists()


def test_an_episode_wider_than_its_shard_says_is_refused(cameras, tmp_path):
    """A camera-design shard relabelled as links only: the export names the episode and the
    widths instead of writing 10 columns under 7 names."""
    wrong = tmp_path / "wrong"
    shutil.copytree(cameras, wrong)
    with h5py.File(shard_paths(wrong)[0], "a") as f:
        f.attrs["design_variables"] = json.dumps(list(DESIGN_VARIABLES[:7]))
    with pytest.raises(ExportError, match="demo_0: a design of 10 entries where its shard's"):
        export_lerobot(wrong, tmp_path / "lr")
