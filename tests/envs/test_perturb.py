"""magic perturb: expert-labelled states near the demonstrations (reach), resumable and checked."""

import json

import h5py
import numpy as np
import pytest

from morphgym.collect import CollectConfig, collect
from morphgym.dataset import shard_paths
from morphgym.errors import EnvConfigError
from morphgym.perturb import PerturbConfig, perturb

SIZE = 24


@pytest.fixture(scope="module")
def reach_data(tmp_path_factory):
    out = tmp_path_factory.mktemp("reach")
    collect(
        CollectConfig(
            task="reach", episodes=3, morph="random", out=out, image_size=SIZE, unit_size=2
        )
    )
    return out


def episodes(folder):
    out = []
    for path in shard_paths(folder):
        with h5py.File(path, "r") as f:
            for name in sorted(f["data"], key=lambda n: int(n.split("_")[1])):
                g = f["data"][name]
                out.append(
                    {
                        "attrs": dict(g.attrs),
                        "actions": g["actions"][:],
                        "ee": g["obs/privileged/ee"][:, :3],
                        "goal": g["obs/goal"][:],
                        "image": g["obs/image"][:],
                        "qpos": g["qpos"][:],
                        "morph": g["obs/morph"][:],
                    }
                )
    return out


def test_labels_lead_back_to_the_goal(reach_data, tmp_path):
    out = tmp_path / "perturbed"
    summary = perturb(PerturbConfig(data=reach_data, out=out, frames=6, joints=0.3))
    assert [p.name for p in shard_paths(out)] == [p.name for p in shard_paths(reach_data)]
    source, made = episodes(reach_data), episodes(out)
    assert summary["episodes"] == len(source) == len(made)
    assert summary["frames"] == 6 * len(source)
    for demo, ep in zip(source, made):
        assert ep["attrs"]["source"] == "expert-perturbed" and ep["attrs"]["success"]
        assert ep["attrs"]["seed"] == demo["attrs"]["seed"]
        np.testing.assert_array_equal(ep["morph"], np.repeat(demo["morph"][:1], 6, axis=0))
        np.testing.assert_allclose(ep["goal"], np.repeat(demo["goal"][:1], 6, axis=0))
        assert ep["image"].shape == (6, SIZE, SIZE, 3)
        # Each state is a recorded one with the arm moved: no frame equals a recorded state.
        gaps = np.abs(ep["qpos"][:, None] - demo["qpos"][None]).max(axis=-1)
        assert gaps.min(axis=1).min() > 1e-3
        # The label is the expert's correction: towards the goal, capped at its 3 cm per step.
        offset = ep["goal"][:, :3] - ep["ee"]
        step = ep["actions"][:, :3]
        far = np.linalg.norm(offset, axis=1) > 0.03
        cos = (step * offset).sum(1) / np.linalg.norm(step, axis=1) / np.linalg.norm(offset, axis=1)
        assert np.all(cos[far] > 0.95), cos
        assert np.all(np.linalg.norm(step, axis=1) <= 0.03 + 1e-6)


def test_rerun_resumes_and_settings_must_match(reach_data, tmp_path):
    out = tmp_path / "perturbed"
    cfg = PerturbConfig(data=reach_data, out=out, frames=2, joints=0.1, seed=3)
    perturb(cfg)
    first = {p.name: p.stat().st_mtime_ns for p in shard_paths(out)}
    victim = shard_paths(out)[0]
    with h5py.File(victim, "r") as f:
        before = f["data/demo_0/actions"][:]
    victim.unlink()  # a kill before this shard was written
    perturb(cfg)
    again = {p.name: p.stat().st_mtime_ns for p in shard_paths(out)}
    assert set(again) == set(first)
    assert all(again[n] == first[n] for n in first if n != victim.name)  # the rest is kept
    with h5py.File(victim, "r") as f:
        np.testing.assert_array_equal(f["data/demo_0/actions"][:], before)  # same draws
    assert json.loads((out / "perturb.json").read_text())["frames"] == 2 * len(episodes(reach_data))
    with pytest.raises(EnvConfigError, match="other settings"):
        perturb(PerturbConfig(data=reach_data, out=out, frames=3, joints=0.1, seed=3))


def test_bad_input_is_refused(reach_data, tmp_path):
    with pytest.raises(EnvConfigError, match="joints"):
        PerturbConfig(data=reach_data, out=tmp_path / "p", joints=0.0)
    with pytest.raises(EnvConfigError, match="frames"):
        PerturbConfig(data=reach_data, out=tmp_path / "p", frames=0)
    with pytest.raises(EnvConfigError, match="source folder"):
        PerturbConfig(data=reach_data, out=reach_data)
    with pytest.raises(EnvConfigError, match="collect a dataset first"):
        perturb(PerturbConfig(data=tmp_path / "empty", out=tmp_path / "p"))
    pick = tmp_path / "pick"
    collect(CollectConfig(task="pick", episodes=1, morph="human", out=pick, image_size=SIZE))
    with pytest.raises(EnvConfigError, match="needs reach"):
        perturb(PerturbConfig(data=pick, out=tmp_path / "p"))
