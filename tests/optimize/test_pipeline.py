"""The stages joined: morphgym's collected data read by prism, trained, and scored by the evaluator."""

import json

import h5py
import numpy as np
import pytest

from morphgym.collect import CollectConfig, collect
from morphgym.constants import MAX_EPISODE_STEPS
from optimize.evaluate import EvaluationError, evaluate
from prism import PRISMConfig, PrismDataset, Trainer, load_policy


def test_collect_train_evaluate(tmp_path):
    """A dataset written by morphgym loads in prism (schema agreement), trains, and drives the env."""
    data = tmp_path / "data"
    collect(
        CollectConfig(task="pick", episodes=2, morph="random", out=data, image_size=32, unit_size=2)
    )
    dataset = PrismDataset(data)
    assert dataset.num_episodes == 2
    sample = dataset[0]
    assert sample["image"].shape == (32, 32, 3) and sample["privileged"].shape[-1] == 42
    run = tmp_path / "run"
    cfg = PRISMConfig(out=run, steps=4, batch_size=8, device="cpu", num_workers=0, progress=False)
    Trainer(cfg).fit(dataset)
    policy = load_policy(run)
    result = evaluate(str(run), None, "pick", episodes=2, image_size=32, envs_per_worker=2)
    # four optimiser steps do not pick a cube: both episodes fail and run to the time limit
    assert result.successes == (False, False) and result.success_rate == 0.0
    assert result.steps == (MAX_EPISODE_STEPS, MAX_EPISODE_STEPS)
    # no image size given: the one the policy was trained on (32), read back from the run
    assert evaluate(str(run), None, "pick", episodes=2, envs_per_worker=2) == result
    # a notebook holds the loaded policy: the same episodes as its path
    assert evaluate(policy, None, "pick", episodes=2, image_size=32, envs_per_worker=2) == result
    with pytest.raises(EvaluationError, match=r"policy int 3 is none of: a path"):
        evaluate(3, None, "pick", episodes=2)  # type: ignore[arg-type]
    with pytest.raises(EvaluationError, match="are a loaded policy's own"):
        evaluate(policy, None, "pick", episodes=2, precision="bfloat16")
    fast = evaluate(
        str(run), None, "pick", episodes=2, image_size=32, envs_per_worker=2, precision="bfloat16"
    )
    assert fast.seeds == result.seeds and len(fast.steps) == 2
    assert json.loads((run / "config.json").read_text())["steps"] == 4
    with h5py.File(sorted(data.glob("*.hdf5"))[0], "r") as f:
        g = f["data/demo_0"]
        obs = {
            "image": g["obs/image"][0],
            "goal": g["obs/goal"][0],
            "task": g["obs/task"][0],
            "morph": g["obs/morph"][0],
            "privileged": {k: g[f"obs/privileged/{k}"][0] for k in g["obs/privileged"]},
        }
    for mode in ("onboard", "privileged"):
        action = policy.act(obs, mode=mode)
        assert action.shape == (8,) and np.isfinite(action).all()
        assert abs(np.linalg.norm(action[3:7]) - 1.0) < 1e-5
