"""magic export: the LeRobot export checked by lerobot-doctor and read back with pyarrow and pandas,
the Minari export read back by Minari; both from a tiny dataset collected here (format 3)."""

import io
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from morphgym.collect import CollectConfig, collect
from morphgym.constants import LINKS
from morphgym.dataset import episode_groups, read_observations, shard_paths
from morphgym.env import MorphEnv
from morphgym.errors import ExportError
from morphgym.export import ExportConfig, export
from morphgym.export.lerobot import export_lerobot
from morphgym.export.minari import export_minari
from morphgym.schema import PRIVILEGED_KEYS, PRIVILEGED_NAMES, PRIVILEGED_SIZES

SIZE = 24  # tiny images keep collection fast
DOCTOR = Path(sys.executable).with_name("lerobot-doctor")


@pytest.fixture(scope="module")
def source(tmp_path_factory):
    """Two reach episodes of random designs, as magic collect writes them."""
    out = tmp_path_factory.mktemp("data")
    cfg = CollectConfig(
        task="reach", episodes=2, morph="random", out=out, image_size=SIZE, unit_size=2
    )
    assert collect(cfg)["episodes"] == 2
    return out


@pytest.fixture(scope="module")
def episodes(source):
    """The source's episodes: attributes and arrays, in dataset order."""
    return [
        {
            "seed": int(g.attrs["seed"]),
            "steps": int(g.attrs["num_steps"]),
            "success": bool(g.attrs["success"]),
            "actions": g["actions"][()],
            "obs": read_observations(g),
            "all_obs": read_observations(g, final=True),
        }
        for g in episode_groups(source)
    ]


@pytest.fixture(scope="module")
def lerobot(source, tmp_path_factory):
    return export_lerobot(source, tmp_path_factory.mktemp("lr") / "reach")


def doctor(folder):
    return subprocess.run(
        [str(DOCTOR), "check", str(folder), "--ci"], capture_output=True, text=True, timeout=300
    )


def test_format_3_holds_the_final_observation(source, episodes):
    """Each collected episode holds T + 1 observations; the last is obs_final's one step."""
    for ep in episodes:
        assert ep["all_obs"]["image"].shape == (ep["steps"] + 1, SIZE, SIZE, 3)
        for key, width in PRIVILEGED_SIZES.items():
            assert ep["all_obs"]["privileged"][key].shape == (ep["steps"] + 1, width)
        np.testing.assert_array_equal(ep["all_obs"]["goal"][:-1], ep["obs"]["goal"])
    assert {k: len(v) for k, v in PRIVILEGED_NAMES.items()} == PRIVILEGED_SIZES


def test_prism_reads_format_3(source, episodes):
    """prism's reader takes a format-3 folder as it took format 2: every step, the same arrays."""
    from prism import PrismDataset

    dataset = PrismDataset(source)
    assert len(dataset) == sum(ep["steps"] for ep in episodes)
    np.testing.assert_array_equal(dataset[0]["image"], episodes[0]["obs"]["image"][0])


def test_lerobot_export_passes_the_doctor(lerobot):
    """lerobot-doctor finds no failure in the export (exit 0)."""
    result = doctor(lerobot)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-2000:]


def test_a_broken_export_fails_the_doctor(lerobot, tmp_path):
    """A copy whose info.json miscounts the frames fails lerobot-doctor (exit 1)."""
    broken = tmp_path / "broken"
    shutil.copytree(lerobot, broken)
    info_path = broken / "meta" / "info.json"
    info = json.loads(info_path.read_text())
    info["total_frames"] += 1
    info_path.write_text(json.dumps(info))
    assert doctor(broken).returncode != 0


def test_lerobot_metadata_reads_back(lerobot, episodes):
    """What lerobot-doctor does not check: the task strings are the tasks table's pandas index,
    episodes come in order with contiguous frame ranges, the totals and the stats' shapes."""
    import pandas as pd
    import pyarrow.parquet as pq

    tasks = pd.read_parquet(lerobot / "meta" / "tasks.parquet")
    assert list(tasks.index) == ["reach the goal pose"] and list(tasks["task_index"]) == [0]
    rows = pq.read_table(lerobot / "meta" / "episodes" / "chunk-000" / "file-000.parquet")
    rows = rows.to_pylist()
    assert [r["episode_index"] for r in rows] == [0, 1]
    assert [r["length"] for r in rows] == [ep["steps"] for ep in episodes]
    assert rows[0]["dataset_from_index"] == 0
    assert rows[0]["dataset_to_index"] == rows[1]["dataset_from_index"]
    assert rows[1]["dataset_to_index"] == sum(ep["steps"] for ep in episodes)
    assert [r["tasks"] for r in rows] == [["reach the goal pose"]] * 2
    info = json.loads((lerobot / "meta" / "info.json").read_text())
    assert (info["codebase_version"], info["fps"]) == ("v3.0", 20)
    assert (info["total_episodes"], info["total_frames"], info["total_tasks"]) == (
        2,
        rows[1]["dataset_to_index"],
        1,
    )
    assert info["features"]["observation.environment_state"]["names"][:2] == [
        "joints.shoulder_pan",
        "joints.shoulder_lift",
    ]
    # link designs (no camera mount): the seven links, as before the camera joined the design
    assert info["features"]["observation.morphology"] == {
        "dtype": "float32",
        "shape": [7],
        "names": list(LINKS),
    }
    stats = json.loads((lerobot / "meta" / "stats.json").read_text())
    assert set(stats) == set(info["features"])
    keys = {"min", "max", "mean", "std", "count", "q01", "q10", "q50", "q90", "q99"}
    for feature, entry in stats.items():
        assert set(entry) == keys, feature
    image = stats["observation.images.onboard"]
    assert np.asarray(image["mean"]).shape == (3, 1, 1)
    assert 0 <= np.min(image["min"]) <= np.max(image["max"]) <= 1
    actions = np.concatenate([ep["actions"] for ep in episodes])
    np.testing.assert_allclose(stats["action"]["mean"], actions.mean(axis=0), rtol=1e-5, atol=1e-6)
    # lerobot's std is sqrt(E[x²] − E[x]²) in float32: about 1e-3 off for the quaternion near 1
    np.testing.assert_allclose(stats["action"]["std"], actions.std(axis=0), rtol=1e-4, atol=1e-3)
    assert stats["action"]["count"] == [len(actions)]


def test_lerobot_frames_equal_the_source(lerobot, episodes):
    """Actions, images (PNG) and the state vectors equal the HDF5 source exactly; timestamps are
    frame_index / fps and the global index runs 0, 1, … without a gap."""
    import pyarrow.parquet as pq
    from PIL import Image

    data = pq.read_table(lerobot / "data" / "chunk-000" / "file-000.parquet").to_pydict()
    assert data["index"] == list(range(sum(ep["steps"] for ep in episodes)))
    frame = 0
    for k, ep in enumerate(episodes):
        rows = slice(frame, frame + ep["steps"])
        frame += ep["steps"]
        assert data["episode_index"][rows] == [k] * ep["steps"]
        np.testing.assert_array_equal(np.array(data["action"][rows], np.float32), ep["actions"])
        images = [np.asarray(Image.open(io.BytesIO(d["bytes"]))) for d in data[
            "observation.images.onboard"][rows]]  # fmt: skip
        np.testing.assert_array_equal(np.stack(images), ep["obs"]["image"])
        state = np.concatenate([ep["obs"]["goal"], ep["obs"]["task"]], axis=1)
        np.testing.assert_array_equal(np.array(data["observation.state"][rows], np.float32), state)
        privileged = np.concatenate([ep["obs"]["privileged"][k] for k in PRIVILEGED_KEYS], axis=1)
        environment = np.array(data["observation.environment_state"][rows], np.float32)
        np.testing.assert_array_equal(environment, privileged)
        np.testing.assert_array_equal(
            np.array(data["timestamp"][rows], np.float32),
            (np.arange(ep["steps"]) / 20).astype(np.float32),
        )
        done = data["next.done"][rows]
        assert done == [False] * (ep["steps"] - 1) + [True]
        assert data["next.success"][rows] == [d and ep["success"] for d in done]


@pytest.mark.parametrize("codec", ["h264", "av1"])
def test_lerobot_video_export(source, episodes, codec, tmp_path):
    """--video: the doctor passes, the mp4 holds every frame, close to the source (lossy)."""
    import av

    try:
        out = export_lerobot(source, tmp_path / "v", video=codec)
    except ExportError as error:  # this PyAV build lacks the encoder: the error names it
        assert "has no" in str(error) and "--video none" in str(error)
        pytest.skip(str(error))
    result = doctor(out)
    assert result.returncode == 0, result.stdout[-3000:]
    info = json.loads((out / "meta" / "info.json").read_text())
    assert info["features"]["observation.images.onboard"]["dtype"] == "video"
    assert info["features"]["observation.images.onboard"]["info"]["video.fps"] == 20
    path = out / "videos" / "observation.images.onboard" / "chunk-000" / "file-000.mp4"
    with av.open(str(path)) as container:
        decoded = list(container.decode(video=0))
    frames = np.stack([f.to_ndarray(format="rgb24") for f in decoded])
    # lerobot seeks frames by timestamp within 1e-4 s: frame i sits at i / fps exactly
    assert [float(f.pts * f.time_base) for f in decoded] == [i / 20 for i in range(len(decoded))]
    source_frames = np.concatenate([ep["obs"]["image"] for ep in episodes])
    assert frames.shape == source_frames.shape
    assert np.abs(frames.astype(float) - source_frames).mean() < 12  # lossy, but the same images


def test_an_interrupted_export_leaves_no_finished_folder(source, tmp_path):
    """An export that raises halfway (a shard whose last episode lost its images) leaves neither
    the folder nor its staging copy; a finished export is refused unless overwrite, and a folder
    that is no export is never replaced."""
    broken = tmp_path / "broken"
    shutil.copytree(source, broken)
    with h5py.File(shard_paths(broken)[-1], "a") as f:
        del f[f"data/demo_{len(f['data']) - 1}/obs/image"]
    out = tmp_path / "out"
    with pytest.raises(KeyError):
        export_lerobot(broken, out)
    assert not out.exists() and list(tmp_path.iterdir()) == [broken]
    export_lerobot(source, out)
    with pytest.raises(ExportError, match="finished export; pass --overwrite"):
        export_lerobot(source, out)
    assert export_lerobot(source, out, overwrite=True) == out
    (tmp_path / "notes").mkdir()
    (tmp_path / "notes" / "keep.txt").write_text("mine")
    with pytest.raises(ExportError, match="no finished export: not touching it"):
        export_lerobot(source, tmp_path / "notes", overwrite=True)
    assert (tmp_path / "notes" / "keep.txt").read_text() == "mine"


@pytest.mark.parametrize("data_format", ["hdf5", "arrow"])
def test_minari_round_trip(source, episodes, data_format, tmp_path, monkeypatch):
    """Minari's loader returns the same actions, images and T + 1 observations per episode, and
    the seeds (no other episode metadata for link designs); recover_environment() makes a
    MorphEnv that resets to an episode's first image."""
    import minari

    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    export(ExportConfig(format="minari", data=source, name="morphgym/reach-v0",
                        minari_format=data_format))  # fmt: skip
    dataset = minari.load_dataset("morphgym/reach-v0")
    assert dataset.total_episodes == 2 and not list(tmp_path.glob("**/.*tmp-*"))
    metadata = list(dataset.storage.get_episode_metadata([0, 1]))
    for ep, got, meta in zip(episodes, dataset.iterate_episodes(), metadata):
        assert len(got.actions) == ep["steps"] and meta["seed"] == ep["seed"]
        assert set(meta) == {"id", "seed", "total_steps"}
        np.testing.assert_array_equal(got.actions, ep["actions"])
        np.testing.assert_array_equal(got.observations["image"], ep["all_obs"]["image"])
        np.testing.assert_array_equal(
            got.observations["privileged"]["ee_cmd"], ep["all_obs"]["privileged"]["ee_cmd"]
        )
        assert got.terminations[-1] == ep["success"] and got.rewards.sum() == ep["success"]
    env = dataset.recover_environment()
    try:
        assert isinstance(env.unwrapped, MorphEnv) and env.unwrapped.image_size == SIZE
        assert not env.unwrapped.camera_design and "camera_design" not in env.spec.kwargs
        obs, _ = env.reset(seed=episodes[1]["seed"])
        np.testing.assert_array_equal(obs["image"], episodes[1]["obs"]["image"][0])
    finally:
        env.close()


def test_minari_refuses_a_format_2_folder(source, tmp_path, monkeypatch):
    """A folder without final observations (format 2) is refused, naming the version."""
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    old = tmp_path / "old"
    shutil.copytree(source, old)
    for path in shard_paths(old):
        with h5py.File(path, "a") as f:
            f.attrs["format_version"] = 2
            for name in f["data"]:
                del f[f"data/{name}/obs_final"]
    with pytest.raises(ExportError, match="format_version 2; this export reads 3"):
        export_minari(old, "reach-v0")
    assert export_lerobot(old, tmp_path / "lr").exists()  # LeRobot needs no final observation


def test_bad_arguments_name_the_value(source, tmp_path):
    """An unknown format, a missing --out or --name, a bad Minari id and a folder without shards
    each raise an error naming what is wrong."""
    with pytest.raises(ExportError, match="unknown format 'parquet'"):
        ExportConfig(format="parquet", data=source)  # type: ignore[arg-type]
    with pytest.raises(ExportError, match="pass --out"):
        ExportConfig(format="lerobot", data=source)
    with pytest.raises(ExportError, match="pass --name"):
        ExportConfig(format="minari", data=source)
    with pytest.raises(ExportError, match="no shard-"):
        export_lerobot(tmp_path, tmp_path / "out")
    with pytest.raises(ExportError, match="is not a folder"):
        export_lerobot(tmp_path / "missing", tmp_path / "out")
    with pytest.raises(ExportError, match="--name 'reach' is no Minari dataset id"):
        export_minari(source, "reach")
    perturbed = tmp_path / "perturbed"
    shutil.copytree(source, perturbed)
    with h5py.File(shard_paths(perturbed)[0], "a") as f:
        f["data/demo_0"].attrs["source"] = "expert-perturbed"
    with pytest.raises(ExportError, match="demo_0 is expert-perturbed: unrelated states"):
        export_lerobot(perturbed, tmp_path / "out")


def test_magic_export_prints_a_refusal_as_one_line(tmp_path, capsys):
    """magic export of a folder without shards exits 2 with one line naming the folder."""
    from optimize.app.cli import main

    assert main(["export", "--format", "lerobot", "--data", str(tmp_path), "--out", "x"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"magic export: error: no shard-*.hdf5 shard in {str(tmp_path)!r}")


def test_magic_export_runs_without_torch(source, tmp_path):
    """`magic export` is a subcommand of magic; an export of either format loads no torch."""
    code = (
        "import sys; from optimize.app.cli import main; "
        f"main(['export', '--format', 'lerobot', '--data', {str(source)!r}, "
        f"'--out', {str(tmp_path / 'lr')!r}]); "
        f"main(['export', '--format', 'minari', '--data', {str(source)!r}, '--name', 'r-v0']); "
        "print([m for m in sys.modules if m == 'torch' or m.startswith('torch.')])"
    )
    env = {**os.environ, "MINARI_DATASETS_PATH": str(tmp_path / "minari")}
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300
    )
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.strip().splitlines()[-1] == "[]"
    assert (tmp_path / "lr" / "meta" / "info.json").is_file()
    assert (tmp_path / "minari" / "r-v0" / "data" / "metadata.json").is_file()
