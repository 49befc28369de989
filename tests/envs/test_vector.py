"""make_vec: a vector env whose sub-envs have their own designs."""

import numpy as np
import pytest

import morphgym
from morphgym import Morphology, make_vec


@pytest.mark.parametrize("mode", ["sync", "async"])
def test_each_sub_env_has_its_design(mode):
    """Sub-env i reports design i; stepping returns batched observations."""
    designs = [Morphology.human(), Morphology(bicep=0.3), Morphology.minimum()]
    envs = make_vec("MorphReach-v0", designs, vectorization_mode=mode, image_size=24)
    obs, _ = envs.reset(seed=0)
    np.testing.assert_allclose(obs["morph"], np.stack([d.to_array() for d in designs]), atol=1e-6)
    assert obs["image"].shape == (3, 24, 24, 3)
    actions = np.zeros((3, 8), np.float32)
    actions[:, 3] = 1.0
    obs, rewards, *_ = envs.step(actions)
    assert obs["privileged"]["joints"].shape == (3, 8) and rewards.shape == (3,)
    envs.close()


def test_matches_single_envs():
    """The sync vector env steps exactly like separate envs with the same seeds."""
    import gymnasium as gym

    designs = [Morphology(forearm=0.1), Morphology(torso=-0.2)]
    envs = make_vec("MorphPick-v0", designs, image_size=24)
    obs, _ = envs.reset(seed=[3, 4])
    for i, design in enumerate(designs):
        single, _ = gym.make("MorphPick-v0", morph=design, image_size=24).reset(seed=3 + i)
        np.testing.assert_array_equal(obs["image"][i], single["image"])


def test_bad_arguments():
    """Unknown ids and modes are named with the valid choices."""
    with pytest.raises(ValueError, match="unknown env id"):
        make_vec("Reach-v0", [None])
    with pytest.raises(ValueError, match="'thread' is not 'sync' or 'async'"):
        make_vec("MorphReach-v0", [Morphology()], vectorization_mode="thread")
    assert morphgym.make_vec is make_vec
