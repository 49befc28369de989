"""The warp backend end to end on warp's CPU device: collect → train → evaluate, and the batched
evaluator's agreement with the C backend's for the scripted expert."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest

from morphgym import EnvConfigError, Morphology
from morphgym.collect import CollectConfig, collect
from morphgym.constants import MAX_EPISODE_STEPS
from morphgym.dataset import episode_groups, read_shard_attrs, shard_paths
from optimize.evaluate import EvalConfig, EvaluationError, evaluate
from prism import PRISMConfig, PrismDataset, Trainer

pytest.importorskip("mujoco_warp", reason="the warp extra (pip install 'morphgym[warp]')")
from optimize.evaluate_warp import evaluate_designs

SEED = 1_000_000


def test_expert_scores_on_warp_as_on_c() -> None:
    """The expert's episodes of the human reach design: the same successes and steps on both
    backends (the same seeded starts; the batched IK equals mink's QP without turns)."""
    c = evaluate(None, None, "reach", 4, SEED, mode="expert", image_size=16)
    warp = evaluate(
        None, None, "reach", 4, SEED, mode="expert", image_size=16, backend="warp", device="cpu"
    )
    assert warp.seeds == c.seeds
    assert warp.successes == c.successes == (True,) * 4
    assert warp.steps == c.steps
    with pytest.raises(EvaluationError, match="'process', 'ray' or 'warp'"):
        EvalConfig(backend="gpu")  # type: ignore[arg-type]


@pytest.mark.slow
def test_collect_train_evaluate_on_warp(tmp_path) -> None:
    """A tiny run on the warp backend: ``magic collect --backend warp`` writes the C backend's
    format and designs (a C collection into its folder refused), the dataset trains PRISM, and
    one batch of worlds scores
    two designs × two episodes with the policy. (A world's episode does not depend on its batch
    beyond the policy's rounding: a batch of 2 against 4 ended 1e-7 to 1e-6 m apart, measured.)"""
    data = tmp_path / "data"
    collect(
        CollectConfig(
            task="reach",
            episodes=2,
            backend="warp",
            device="cpu",
            unit_size=2,
            image_size=16,
            out=data,
        )
    )
    # the dataset: the C backend's designs for the same attempts, its format, the renderer named
    attrs = read_shard_attrs(shard_paths(data)[0])
    assert attrs["backend"] == "warp" and attrs["renderer"] == "mujoco_warp-raycast"
    for attempt in attrs["attempts"]:
        ref = gym.make("MorphReach-v0", morph="random", image_size=16).unwrapped
        ref.reset_state(seed=attempt["seed"])
        np.testing.assert_allclose(attempt["morph"], ref.morph.to_array())
        ref.close()
    for g in episode_groups(data):
        assert g["obs/image"].shape[1:] == (16, 16, 3) and g["obs_final/image"].shape[0] == 1
        assert len(g["actions"]) == g.attrs["num_steps"] > 20  # success holds > 20 steps
    with pytest.raises(EnvConfigError, match="never mixes two renderers"):
        collect(CollectConfig(task="reach", episodes=2, unit_size=2, image_size=16, out=data))
    run = tmp_path / "run"
    cfg = PRISMConfig(out=run, steps=4, batch_size=8, device="cpu", num_workers=0, progress=False)
    Trainer(cfg).fit(PrismDataset(data))
    designs = [None, Morphology.sample(np.random.default_rng(3))]
    config = EvalConfig(episodes=2, seed=SEED, backend="warp", device="cpu")
    both = evaluate_designs(str(run), designs, "reach", config, device="cpu")
    assert [r.seeds for r in both] == [(SEED, SEED + 1)] * 2
    for r in both:  # four optimiser steps do not reach: every episode runs to the time limit
        assert r.successes == (False, False) and r.steps == (MAX_EPISODE_STEPS,) * 2
        assert set(r.final[0]) >= {"goal_distance", "goal_angle"}


def test_search_on_warp_asks_for_a_batch_of_designs(tmp_path) -> None:
    """``--eval.backend warp``: Optuna's trials of a batch run as one batch of worlds per rung; each
    told trial's value is its design's expert rate on warp, the episodes of the process loop."""
    from optimize.search import SearchConfig, open_study, search

    cfg = SearchConfig(
        objective="expert", budget=3, parallel=2, episodes=2, out=tmp_path, sampler="random",
        top_k=1, top_k_episodes=2, eval=EvalConfig(image_size=16, backend="warp", device="cpu"),
    )  # fmt: skip
    summary = search(cfg)
    trials = open_study(cfg).trials
    assert [t.state.name for t in trials] == ["COMPLETE"] * 3
    assert trials[0].user_attrs.get("baseline") == "human" and summary["complete"] == 3
    for t in trials[1:]:
        design = Morphology.from_any(t.params)
        again = evaluate(None, design, "reach", config=dataclasses.replace(
            cfg.eval, mode="expert", episodes=2, seed=cfg.eval.seed))  # fmt: skip
        assert t.value == again.success_rate


def test_camera_designs_score_on_warp_as_on_c() -> None:
    """A design that moves the camera (and the human one beside it in the same batch) scores on
    warp with the C backend's successes and steps; its result holds the ten design variables."""
    moved = Morphology(camera_height=0.1, camera_pitch=0.3)
    config = EvalConfig(episodes=2, seed=SEED, mode="expert", image_size=16, backend="warp")
    both = evaluate_designs(None, [None, moved], "reach", config, device="cpu")
    c = evaluate(None, moved, "reach", 2, SEED, mode="expert", image_size=16)
    assert both[1].morph == tuple(moved.design_array()) == c.morph
    assert len(both[0].morph) == 7
    assert (both[1].successes, both[1].steps) == (c.successes, c.steps)
