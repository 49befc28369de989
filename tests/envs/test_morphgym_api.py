"""The public names of morphgym: what ``import morphgym`` gives a Gymnasium user."""

import gymnasium as gym

import morphgym


def test_every_public_name_resolves():
    """Each name in morphgym.__all__ is an attribute of the package."""
    assert [name for name in morphgym.__all__ if not hasattr(morphgym, name)] == []


def test_morph_env_is_exported_and_registered():
    """morphgym.MorphEnv is public and is the class gym.make builds for MorphReach-v0."""
    assert "MorphEnv" in morphgym.__all__
    env = gym.make("MorphReach-v0", image_size=24)
    try:
        assert type(env.unwrapped) is morphgym.MorphEnv
    finally:
        env.close()
