"""make_vec: a vector env whose sub-envs have their own designs; gymnasium.make_vec's async mode."""

import os
import signal
import subprocess
import sys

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


# gymnasium.make_vec in a fresh interpreter, so that a hang (a forked worker waiting on llvmpipe
# threads that did not survive the fork) fails the test instead of the suite. argv: the context
# ("default": gymnasium's own), then "parent-renders" to render an env in the parent first.
_GYM_MAKE_VEC = """
import sys

import gymnasium as gym
import numpy as np

import morphgym

context, parent_renders = sys.argv[1], "parent-renders" in sys.argv[2:]
vector_kwargs = {} if context == "default" else {"vector_kwargs": {"context": context}}
if parent_renders:
    env = gym.make("MorphReach-v0", image_size=32, render_mode="rgb_array")
    parent_image = env.reset(seed=0)[0]["image"]
    overview = env.render()
envs = gym.make_vec(
    "MorphReach-v0", num_envs=2, vectorization_mode="async", image_size=32, **vector_kwargs
)
obs, _ = envs.reset(seed=0)
if parent_renders:
    np.testing.assert_array_equal(obs["image"][0], parent_image)  # sub-env 0 has seed 0
actions = np.zeros((2, 8), np.float32)
actions[:, 3] = 1.0
for _ in range(3):
    obs, *_ = envs.step(actions)
image = obs["image"]
assert image.shape == (2, 32, 32, 3) and image.dtype == np.uint8, (image.shape, image.dtype)
assert image.min() < image.max(), "the images are blank"
envs.close()
if parent_renders:  # the parent's renderers made their GL contexts again after the fork
    np.testing.assert_array_equal(env.reset(seed=0)[0]["image"], parent_image)
    np.testing.assert_array_equal(env.render(), overview)
    env.close()
print("ok")
"""


def _run_gym_make_vec(*args: str, timeout: float = 90.0) -> None:
    process = subprocess.Popen(
        [sys.executable, "-c", _GYM_MAKE_VEC, *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,  # one process group: a timeout kills the workers too
    )
    try:
        output, _ = process.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(process.pid, signal.SIGKILL)
        output, _ = process.communicate()
        pytest.fail(f"gymnasium.make_vec{args} hung for {timeout:.0f} s:\n{output}")
    assert process.returncode == 0 and "ok" in output.splitlines(), output


@pytest.mark.parametrize("context", ["default", "fork", "spawn"])
def test_gymnasium_make_vec_async(context):
    """gymnasium.make_vec(..., vectorization_mode="async") resets, steps and renders in each context."""
    _run_gym_make_vec(context)
