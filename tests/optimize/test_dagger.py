"""DAgger rounds: relabelled rollouts on disk, training on the union, resume, and bad settings."""

import h5py
import numpy as np
import pytest

from morphgym import ENV_IDS
from morphgym.collect import CollectConfig, collect
from optimize.app.dagger import DaggerConfig, DaggerError, dagger, dagger_cost, rollout_folders
from optimize.evaluate import evaluate
from prism import PRISMConfig, PrismDataset, Trainer, load_policy


@pytest.fixture(scope="module")
def expert_run(tmp_path_factory):
    """Three reach demonstrations at 24 px and a PRISM policy trained 3 steps on them."""
    root = tmp_path_factory.mktemp("dagger")
    data = root / "data"
    collect(CollectConfig(task="reach", episodes=3, out=data, image_size=24, unit_size=3))
    cfg = PRISMConfig(out=root / "run", steps=3, batch_size=8, num_workers=0, progress=False)
    Trainer(cfg).fit(data)
    return root, data


def test_round_relabels_every_visited_state_and_trains_on_the_union(expert_run):
    """π_R drives (beta 0), the expert labels; round 1 fine-tunes on expert data + rollouts."""
    root, data = expert_run
    cfg = DaggerConfig(
        policy=root / "run", data=(data,), out=root / "dg", rounds=1, episodes=3,
        beta=0.0, max_steps=6, steps=5, workers=1, unit_size=2,
    )  # fmt: skip
    [policy] = dagger(cfg)
    shards = sorted((root / "dg" / "round-1" / "data").glob("*.hdf5"))
    assert len(shards) == 2  # units of 2 and 1 rollouts
    with h5py.File(shards[0], "r") as f:
        g = f["data/demo_0"]
        assert g.attrs["source"] == "policy+expert-labels" and g.attrs["seed"] == 2_000_000
        labels, executed = g["actions"][:], g["executed_actions"][:]
        # reach needs a 20-step hold, so no 6-step rollout succeeds
        assert not any(f["data"][d].attrs["success"] for d in f["data"])
    assert len(labels) == 6
    assert np.abs(labels[:, :3]).max() <= 0.03 + 1e-6  # the expert's bounded steps
    assert not np.allclose(labels, executed)  # the policy, not the expert, was executed
    union = PrismDataset([data, root / "dg" / "round-1" / "data"], load_images=False)
    assert union.num_episodes == 3 + 3  # failed rollouts are kept: their labels hold
    assert load_policy(policy).step == 5
    mtimes = [s.stat().st_mtime_ns for s in shards]
    dagger(cfg)  # a rerun finds every unit and the trained round on disk
    assert [s.stat().st_mtime_ns for s in shards] == mtimes
    assert len(evaluate(str(policy), None, "reach", episodes=1, image_size=24).successes) == 1


def test_several_tasks_roll_out_into_a_folder_each(expert_run):
    """A multi-task round rolls out --episodes per task, each task's shards in their own folder,
    and trains on the union; its cost is read back from the shards and the metrics."""
    root, data = expert_run
    cfg = DaggerConfig(
        policy=root / "run", data=(data,), out=root / "dg-multi", rounds=1, episodes=1,
        task=("reach", "pick"), beta=0.0, max_steps=3, steps=2, workers=1,
    )  # fmt: skip
    [policy] = dagger(cfg)
    union = PrismDataset([data, *rollout_folders(cfg, 1)], load_images=False)
    assert union.num_episodes == 3 + 2
    for task in ("reach", "pick"):
        [shard] = sorted((root / "dg-multi" / "round-1" / "data" / task).glob("*.hdf5"))
        with h5py.File(shard, "r") as f:
            assert f.attrs["env_id"] == ENV_IDS[task] and f["data/demo_0"].attrs["task"] == task
            assert len(f["data/demo_0/actions"]) == 3
    assert load_policy(policy).step == 2
    assert 0 < dagger_cost([policy], workers=1) < 600
    assert DaggerConfig(policy=root / "run", data=(data,), task="pick").task == ("pick",)


def test_bad_settings_name_the_value(expert_run, tmp_path):
    """A missing policy, a beta outside [0, 1] or no data is a DaggerError that names it."""
    root, data = expert_run
    with pytest.raises(DaggerError, match="nope"):
        DaggerConfig(policy=tmp_path / "nope", data=(data,))
    with pytest.raises(DaggerError, match="beta"):
        DaggerConfig(policy=root / "run", data=(data,), beta=1.5)
    with pytest.raises(DaggerError, match="missing"):
        DaggerConfig(policy=root / "run", data=(tmp_path / "none",))
    with pytest.raises(DaggerError, match="lift"):
        DaggerConfig(policy=root / "run", data=(data,), task=("pick", "lift"))


def test_target_rotation_policy_runs_as_turns(expert_run):
    """A policy trained with rotation_action="target" outputs orientations; DAgger executes (and
    records) them as the env's turns, at most the expert's 0.15 rad a step, and the evaluator
    runs it in a target-mode env."""
    root, data = expert_run
    cfg = PRISMConfig(
        out=root / "run-target", steps=3, batch_size=8, num_workers=0, progress=False,
        rotation_action="target",
    )  # fmt: skip
    Trainer(cfg).fit(data)
    dg = DaggerConfig(
        policy=root / "run-target", data=(data,), out=root / "dg-target", rounds=1, episodes=1,
        beta=0.0, max_steps=5, steps=2, workers=1, unit_size=1,
    )  # fmt: skip
    dagger(dg)
    [shard] = sorted((root / "dg-target" / "round-1" / "data").glob("*.hdf5"))
    with h5py.File(shard, "r") as f:
        executed = f["data/demo_0/executed_actions"][:]
    turns = 2 * np.arccos(np.clip(np.abs(executed[:, 3]), 0.0, 1.0))
    assert turns.max() <= 0.15 + 1e-4
    assert len(evaluate(str(root / "run-target"), None, "reach", episodes=1, image_size=24).steps)
