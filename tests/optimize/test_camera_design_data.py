"""Data and policy across camera mounts (issue 38 part 2): a collection that draws the mount with
the links, its (10,) design vector in the dataset, PRISM reading the longer vector and acting on
it, and the mistakes refused with errors that say what to do."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from morphgym import EnvConfigError
from morphgym.collect import CollectConfig, collect
from morphgym.dataset import episode_groups, read_shard_attrs, shard_paths
from morphgym.morphology import DESIGN_VARIABLES
from prism import PRISMConfig, PrismDataset, Trainer, load_policy
from prism.errors import DatasetError, ObservationError


def _collect(out, camera_design: bool) -> None:
    collect(
        CollectConfig(
            task="reach",
            episodes=2,
            unit_size=2,
            image_size=16,
            out=out,
            camera_design=camera_design,
        )
    )


def test_collect_train_and_act_across_camera_mounts(tmp_path) -> None:
    data = tmp_path / "cameras"
    _collect(data, camera_design=True)
    attrs = read_shard_attrs(shard_paths(data)[0])
    assert attrs["design_variables"] == list(DESIGN_VARIABLES)
    mounts = []
    for g in episode_groups(data):
        assert g["obs/morph"].shape[1] == 10 and len(g.attrs["morph"]) == 10
        np.testing.assert_allclose(g["obs/morph"][0], g.attrs["morph"], atol=1e-6)
        mounts.append(tuple(g.attrs["morph"][7:]))
    assert len(set(mounts)) == len(mounts)  # each attempt drew its own mount
    dataset = PrismDataset(data)
    assert dataset.morph_width == 10 and dataset.lowdim["morph"].shape[1] == 10
    # magic perturb's expert-labelled frames near these demonstrations keep their mounts
    from morphgym.perturb import PerturbConfig, perturb

    perturbed = tmp_path / "perturbed"
    perturb(PerturbConfig(data=data, out=perturbed, frames=2, joints=0.1))
    assert read_shard_attrs(shard_paths(perturbed)[0])["design_variables"] == list(DESIGN_VARIABLES)
    assert sorted(tuple(g.attrs["morph"][7:]) for g in episode_groups(perturbed)) == sorted(mounts)
    assert PrismDataset([data, perturbed]).morph_width == 10
    run = tmp_path / "run"
    cfg = PRISMConfig(out=run, steps=2, batch_size=8, device="cpu", num_workers=0, progress=False)
    Trainer(cfg).fit(dataset)
    policy = load_policy(run)
    env = gym.make("MorphReach-v0", morph="random", image_size=16, camera_design=True)
    obs, _ = env.reset(seed=7)
    assert policy.act(obs).shape == (8,)
    # a DAgger round rolls the policy out on designs that move the camera, as its data did
    from optimize.app.dagger import DaggerConfig, dagger

    dag = DaggerConfig(
        policy=run, data=(data,), out=tmp_path / "dg", rounds=1, episodes=1, beta=0.0,
        max_steps=3, steps=1, workers=1, unit_size=1,
    )  # fmt: skip
    dagger(dag)
    [rolled] = [g["obs/morph"][:] for g in episode_groups(tmp_path / "dg" / "round-1" / "data")]
    assert rolled.shape == (3, 10) and rolled[0, 7:].any()
    links_only = dict(obs, morph=obs["morph"][:7])
    with pytest.raises(ObservationError, match=r"morph has shape \(7,\); expected \(10,\)"):
        policy.act(links_only)

    plain = tmp_path / "links"
    _collect(plain, camera_design=False)
    assert read_shard_attrs(shard_paths(plain)[0])["design_variables"][-1] == "gripper"
    assert PrismDataset(plain).morph_width == 7
    with pytest.raises(DatasetError, match="one dataset holds designs of one kind"):
        PrismDataset([plain, data])


def test_a_moved_camera_needs_the_setting() -> None:
    with pytest.raises(EnvConfigError, match="add --camera-design"):
        CollectConfig(task="reach", morph='{"camera_pitch": 0.2}')
    warp = CollectConfig(task="reach", backend="warp", camera_design=True)  # since 2026-12-21
    assert warp.dataset_key()["camera_design"] is True
    moved = CollectConfig(task="reach", morph='{"camera_pitch": 0.2}', camera_design=True)
    assert moved.dataset_key()["camera_design"] is True
    assert "camera_design" not in CollectConfig(task="reach").dataset_key()


@pytest.mark.slow
def test_search_both_and_report_across_camera_mounts(tmp_path) -> None:
    """Collect across mounts → train → ``magic optimize --design both`` → report: every trial
    varies links and mount, the human design and today's mount come first, the report shows the
    best design's mount."""
    import json

    from optimize.evaluate import EvalConfig
    from optimize.report import ReportConfig, write_report
    from optimize.search import SearchConfig, open_study, search

    data = tmp_path / "data"
    _collect(data, camera_design=True)
    run = tmp_path / "run"
    train = PRISMConfig(out=run, steps=2, batch_size=8, device="cpu", num_workers=0, progress=False)
    Trainer(train).fit(PrismDataset(data))
    cfg = SearchConfig(
        policy=run, design="both", budget=3, episodes=1, top_k=1, top_k_episodes=1,
        sampler="random", eval=EvalConfig(image_size=16), out=tmp_path / "search",
    )  # fmt: skip
    summary = search(cfg)
    trials = open_study(cfg).trials
    assert all(set(t.params) == set(DESIGN_VARIABLES) for t in trials)
    assert all(v == 0.0 for v in trials[0].params.values())
    assert any(t.params["camera_pitch"] != 0.0 for t in trials[1:])
    best = summary["best"]["morph"]  # the mount too, where it moved (the links' keys where not)
    assert set(best) in (set(DESIGN_VARIABLES), set(DESIGN_VARIABLES[:7]))
    page = write_report(
        ReportConfig(search_dir=tmp_path / "search", out=tmp_path / "r", video_steps=2)
    )
    text = page.read_text()
    assert "## Camera mount" in text and "° down" in text
    assert json.loads((tmp_path / "r" / "report.json").read_text())
    with pytest.raises(Exception, match="not one of"):
        SearchConfig(objective="expert", design="lens")  # type: ignore[arg-type]
