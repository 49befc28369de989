"""morphgym.wrappers: the flat Dict observation that Stable-Baselines3 takes."""

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from gymnasium.utils.env_checker import check_env

from morphgym import EnvConfigError, FlatDictObservation
from morphgym.env import PRIVILEGED_KEYS


@pytest.fixture(scope="module")
def reach():
    """One reach env (48² image, the smallest SB3's default CNN takes is 36²) for the whole module."""
    env = gym.make("MorphReach-v0", image_size=48)
    yield env
    env.close()


def test_flat_space_keys_and_shapes(reach):
    """All privileged keys in one state Box of width 8+9+7+7+2+2+7 = 42, beside the chosen entries."""
    env = FlatDictObservation(reach, keys=("image", "goal", "task", "morph"), privileged=None)
    shapes = {key: box.shape for key, box in env.observation_space.items()}
    assert shapes == {
        "image": (48, 48, 3),
        "goal": (7,),
        "task": (4,),
        "morph": (7,),
        "state": (42,),
    }
    assert all(isinstance(box, spaces.Box) for box in env.observation_space.values())
    assert env.observation_space["image"].dtype == np.uint8
    assert env.observation_space["state"].dtype == np.float32


ALL_PRIVILEGED = PRIVILEGED_KEYS


@pytest.mark.parametrize(
    ("privileged", "order"),
    [(None, ALL_PRIVILEGED), (("ee_cmd", "joints", "ee"), ("joints", "ee", "ee_cmd"))],
)
def test_state_is_the_concatenation_in_env_order(reach, privileged, order):
    """The state Box is the nested arrays concatenated in the env's order, whatever the order asked."""
    env = FlatDictObservation(reach, keys=(), privileged=privileged)
    nested, _ = reach.reset(seed=3)
    flat = env.observation(nested)
    assert list(flat) == ["state"]
    np.testing.assert_array_equal(
        flat["state"], np.concatenate([nested["privileged"][k] for k in order])
    )
    assert env.observation_space.contains(flat)


def test_split_privileged_keeps_one_box_per_key(reach):
    """split_privileged=True gives each selected privileged entry its own Box, equal to the nested one."""
    env = FlatDictObservation(
        reach, keys=("goal",), privileged=("object", "contact"), split_privileged=True
    )
    flat, _ = env.reset(seed=4)
    assert {k: v.shape for k, v in env.observation_space.items()} == {
        "goal": (7,),
        "object": (7,),
        "contact": (2,),
    }
    assert set(flat) == {"goal", "object", "contact"}
    privileged = env.unwrapped.privileged()
    np.testing.assert_array_equal(flat["object"], privileged["object"])
    np.testing.assert_array_equal(flat["contact"], privileged["contact"])


@pytest.mark.parametrize(
    ("kwargs", "named"),
    [
        ({"keys": ("goal", "velocity")}, ["'velocity'", "'image'", "'morph'"]),
        ({"privileged": ("joints", "torque")}, ["'torque'", "'ee_goal'", "'ee_cmd'"]),
        ({"keys": ("privileged",)}, ["'privileged'", "privileged=", "'ee_cmd'"]),
        ({"privileged": ("ee", "ee")}, ["'ee'", "more than once"]),
        ({"keys": (), "privileged": ()}, ["no key"]),
    ],
)
def test_bad_selection_names_the_key_and_the_valid_ones(reach, kwargs, named):
    """An unknown, repeated or empty selection raises EnvConfigError naming the key and the choices."""
    with pytest.raises(EnvConfigError) as caught:
        FlatDictObservation(reach, **kwargs)
    assert all(word in str(caught.value) for word in named), str(caught.value)


def test_a_bare_string_is_refused(reach):
    """keys="goal" (not a sequence of names) raises TypeError rather than reading it letter by letter."""
    with pytest.raises(TypeError, match="'goal'"):
        FlatDictObservation(reach, keys="goal")


def test_a_non_morphgym_env_is_refused():
    """An env without morphgym's privileged Dict raises EnvConfigError naming the keys it needs."""
    with pytest.raises(EnvConfigError, match="'ee_cmd'"):
        FlatDictObservation(gym.make("CartPole-v1"))


def test_gymnasium_check_env_passes():
    """gymnasium's env checker passes on the wrapper around the raw env, image included."""
    raw = gym.make("MorphPick-v0", image_size=48, render_mode="rgb_array").unwrapped
    env = FlatDictObservation(raw, keys=("image", "goal", "task", "morph"))
    with pytest.warns(UserWarning, match="different from the unwrapped"):
        check_env(env)
    env.close()


def test_sb3_check_env_passes(reach):
    """SB3's env checker passes on the wrapped env and warns only about the unnormalised action space."""
    sb3_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    env = FlatDictObservation(reach, keys=("image", "goal", "task", "morph"))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sb3_checker.check_env(env)
    assert [str(w.message) for w in caught if "action space" not in str(w.message)] == []


def test_sb3_refuses_the_raw_nested_dict(reach):
    """SB3 rejects the env's own observation (a Dict inside the Dict) and accepts the wrapped one."""
    preprocessing = pytest.importorskip("stable_baselines3.common.preprocessing")
    with pytest.raises(NotImplementedError, match=r"[Nn]ested"):
        preprocessing.check_for_nested_spaces(reach.observation_space)
    preprocessing.check_for_nested_spaces(FlatDictObservation(reach).observation_space)


@pytest.mark.slow
def test_sb3_ppo_trains_on_privileged_reach():
    """SB3 PPO with MultiInputPolicy runs 2048 steps on privileged reach and predicts valid actions."""
    # It shows that the wrapper plugs into SB3, not that PPO learns reach in 2048 steps.
    sb3 = pytest.importorskip("stable_baselines3")
    env = FlatDictObservation(gym.make("MorphReach-v0", image_size=32))
    model = sb3.PPO(
        "MultiInputPolicy", env, n_steps=256, batch_size=64, n_epochs=2, device="cpu", seed=0
    )
    model.learn(total_timesteps=2048)
    assert model.num_timesteps == 2048
    obs, _ = env.reset(seed=0)
    action, _ = model.predict(obs, deterministic=True)
    assert env.action_space.contains(action)
    env.close()
