"""magic perturb: expert-labelled states near the demonstrations, resumable and checked."""

import json

import h5py
import numpy as np
import pytest

from morphgym.collect import CollectConfig, collect
from morphgym.dataset import episode_groups, shard_paths
from morphgym.errors import EnvConfigError
from morphgym.experts.place import INSERT_TOL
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
    return [
        {
            "attrs": dict(g.attrs),
            "actions": g["actions"][:],
            "ee": g["obs/privileged/ee"][:, :3],
            "object": g["obs/privileged/object"][:],
            "contact": g["obs/privileged/contact"][:],
            "cabinet": g["obs/privileged/cabinet"][:],
            "goal": g["obs/goal"][:],
            "image": g["obs/image"][:],
            "qpos": g["qpos"][:],
            "morph": g["obs/morph"][:],
        }
        for g in episode_groups(folder)
    ]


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
    with pytest.raises(EnvConfigError, match="frames must be >= 0"):
        PerturbConfig(data=reach_data, out=tmp_path / "p", frames=-1)
    with pytest.raises(EnvConfigError, match="frames must be >= 1 to perturb, got 0"):
        perturb(PerturbConfig(data=reach_data, out=tmp_path / "p", frames=0))
    with pytest.raises(EnvConfigError, match="source folder"):
        PerturbConfig(data=reach_data, out=reach_data)
    with pytest.raises(EnvConfigError, match="collect a dataset first"):
        perturb(PerturbConfig(data=tmp_path / "empty", out=tmp_path / "p"))
    pick = tmp_path / "pick"
    collect(CollectConfig(task="pick", episodes=1, morph="human", out=pick, image_size=SIZE))
    with h5py.File(shard_paths(pick)[0], "r+") as f:  # a shard this code did not record
        f["data/demo_0/qpos"][0, 0] += 0.1
    with pytest.raises(EnvConfigError, match="recorded start"):
        perturb(PerturbConfig(data=pick, out=tmp_path / "p"))


@pytest.mark.parametrize("task", ["pick", "place", "close"])
def test_manipulation_frames_leave_the_scene_as_it_was(task, tmp_path):
    """Frames come from the phases before contact; the cube, the doors and the grasp stay as
    recorded, and the label heads for the expert's waypoint of that phase."""
    data, out = tmp_path / task, tmp_path / f"{task}-perturbed"
    collect(CollectConfig(task=task, episodes=2, morph="random", out=data, image_size=SIZE))
    perturb(PerturbConfig(data=data, out=out, frames=8, joints=0.3))
    for demo, ep in zip(episodes(data), episodes(out), strict=True):
        assert ep["attrs"]["source"] == "expert-perturbed" and len(ep["actions"]) == 8
        gaps = np.abs(ep["qpos"][:, None] - demo["qpos"][None]).max(axis=-1)
        assert (gaps.min(axis=1) > 1e-3).mean() >= 0.5  # most frames moved the arm
        # the doors as at the recorded step the frame was drawn from
        door_gap = np.abs(ep["cabinet"][:, None] - demo["cabinet"][None]).max(axis=-1)
        assert door_gap.min(axis=1).max() < 1e-6
        fingers = ep["actions"][:, 7]
        if task == "pick":  # fingers open above the untouched cube, heading for it
            start = np.repeat(demo["object"][:1], 8, axis=0)
            np.testing.assert_allclose(ep["object"], start, atol=1e-4)  # it settles, untouched
            assert np.all(fingers == 1.0) and not ep["contact"][:, 0].any()
            offset = ep["object"][:, :2] - ep["ee"][:, :2]
            step = ep["actions"][:, :2]
            norms = np.linalg.norm(step, axis=1) * np.linalg.norm(offset, axis=1)
            far = np.linalg.norm(offset, axis=1) > 0.01
            assert np.all(((step * offset).sum(1) / norms)[far] > 0.99)
        if task == "place":  # the closed hand carries the cube
            assert np.all(fingers == 0.0) and ep["contact"][:, 0].all()
            np.testing.assert_allclose(ep["object"][:, :3], ep["ee"], atol=0.02)
        if task == "close":  # the door is where the demonstration left it, the hand off it
            assert np.all(fingers == 0.0) and not ep["contact"][:, 0].any()


def test_next_labels_release_the_cube_at_the_insertion_point(tmp_path):
    """``labels="next"`` draws the same states and changes only the labels of frames whose hand is
    within the release's 5 cm of the insertion point: there it is told to open, where ``nearest``
    keeps it closed and inserting; a rerun with the other labelling into that folder is refused."""
    data = tmp_path / "place"
    collect(CollectConfig(task="place", episodes=2, morph="random", out=data, image_size=SIZE))
    near, nxt = tmp_path / "near", tmp_path / "next"
    perturb(PerturbConfig(data=data, out=near, frames=48, joints=0.05))
    perturb(PerturbConfig(data=data, out=nxt, frames=48, joints=0.05, labels="next"))
    opened_frames = 0
    for demo, a, b in zip(episodes(data), episodes(near), episodes(nxt), strict=True):
        np.testing.assert_array_equal(a["qpos"], b["qpos"])
        opened = b["actions"][:, 7] == 1.0
        assert not (a["actions"][:, 7] == 1.0).any()
        np.testing.assert_array_equal(a["actions"][~opened], b["actions"][~opened])
        released = demo["ee"][demo["actions"][:, 7] == 1.0][0]  # the hand where it lets go
        assert np.linalg.norm(b["ee"][opened] - released, axis=1).max(initial=0) < 0.05 + INSERT_TOL
        opened_frames += opened.sum()
    assert opened_frames > 0
    with pytest.raises(EnvConfigError, match="other settings"):
        perturb(PerturbConfig(data=data, out=near, frames=48, joints=0.05, labels="next"))
    meta = near / "perturb.json"  # written before ``labels`` existed: those were ``nearest``
    stored = json.loads(meta.read_text())
    del stored["config"]["labels"]
    meta.write_text(json.dumps(stored))
    assert perturb(PerturbConfig(data=data, out=near, frames=48, joints=0.05))["frames"] == 96


def test_perturbed_labels_come_from_the_folders_expert(tmp_path):
    """A place folder collected with another insert tolerance is labelled by an expert with that
    tolerance (the shard's collection key), not by the default one."""
    from morphgym import perturb as P
    from morphgym.experts.place import RELEASE_EARLY

    data = tmp_path / "place"
    collect(
        CollectConfig(
            task="place", episodes=1, morph="human", out=data, image_size=SIZE,
            insert_tol=RELEASE_EARLY, unit_size=2,
        )
    )  # fmt: skip
    perturb(PerturbConfig(data=data, out=tmp_path / "p", frames=4, joints=0.05))
    expert = P._WORKER["expert"]  # the in-process worker's (workers=1)
    (insert,) = [w for w in expert.plan if w.name == "insert"]
    assert expert.insert_tol == insert.tol == RELEASE_EARLY
    assert P._WORKER["key"] == ("place", SIZE, "fast", RELEASE_EARLY, False)  # no camera designs
