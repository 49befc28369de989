"""Scripted experts at the human design, and their failure classification."""

import gymnasium as gym
import numpy as np
import pytest

import morphgym
from morphgym.experts import FAILURE_REASONS, make_expert


def run_episode(env, expert, seed):
    obs, info = env.reset(seed=seed)
    expert.reset(obs, info)
    actions = []
    for _ in range(200):
        action = expert.act(obs)
        actions.append(action)
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            break
    return info, np.array(actions)


@pytest.mark.parametrize("task", morphgym.TASKS)
def test_expert_succeeds_at_human_design(task):
    """Each task's expert succeeds on 3 seeded episodes at the human design."""
    env = gym.make(morphgym.ENV_IDS[task], image_size=32)
    expert = make_expert(env)
    for seed in range(3):
        info, actions = run_episode(env, expert, seed)
        assert info["is_success"], (task, seed, expert.result)
        assert env.action_space.contains(actions[0].astype(np.float32))


def test_unreachable_goal_is_classified():
    """A reach goal far outside the shortest arm's reach fails as 'unreachable'."""
    env = gym.make("MorphReach-v0", image_size=32, morph=morphgym.Morphology.minimum())
    expert = make_expert(env)
    obs, info = env.reset(seed=0)
    env.unwrapped.task.goal_pose[:3] = [0.9, 0.5, 0.9]
    expert.reset(obs, info)
    for _ in range(200):
        obs, _, terminated, truncated, info = env.step(expert.act(obs))
        if terminated or truncated:
            break
    assert not info["is_success"]
    assert expert.result.failure == "unreachable"
    assert expert.result.failure in FAILURE_REASONS


def test_make_expert_rejects_other_envs():
    """make_expert names what it expected when given a foreign env."""
    with pytest.raises(ValueError, match="expected a morphgym env"):
        make_expert(gym.make("CartPole-v1"))


def test_slerp_schedule_spreads_the_turn_along_the_approach():
    """With `slerp` the reach expert still succeeds, and turns less per step early on than `fast`."""
    env = gym.make("MorphReach-v0", image_size=32)
    turns = {}
    for schedule in ("fast", "slerp"):
        expert = make_expert(env, rotation_schedule=schedule)
        info, actions = run_episode(env, expert, seed=4)
        assert info["is_success"], (schedule, expert.result)
        turns[schedule] = 2 * np.arccos(np.clip(np.abs(actions[:, 3]), 0, 1))  # [rad] per step
    assert turns["fast"][0] > turns["slerp"][0] > 0  # the first step turns, but less
    assert turns["slerp"].max() <= 0.15 + 1e-6
    with pytest.raises(ValueError, match="'spin'"):
        make_expert(env, rotation_schedule="spin")


def test_patient_expert_keeps_to_the_state():
    """DAgger's labeller: no timeout moves the patient expert's plan on while the hand stands
    still, where the collecting expert gives the approach up after 60 steps; its pick plan aims
    at the cube where it lies now; and it succeeds on its own as the collecting expert does."""
    env = gym.make("MorphPick-v0", image_size=32)
    u = env.unwrapped
    hold = np.array([0, 0, 0, 1, 0, 0, 0, 1], dtype=np.float32)  # no move, no turn, open
    plans = {}
    for patient in (False, True):
        expert = make_expert(env)
        expert.patient = patient
        obs, info = env.reset(seed=0)
        expert.reset(obs, info)
        for _ in range(70):
            label = expert.act(obs)
            obs, *_ = env.step(hold)
        plans[patient] = (expert._k, expert.result.failure, label)
    assert plans[False][:2] == (1, "timeout")  # on to the descent, the approach abandoned
    assert plans[True][:2] == (0, None)  # still the approach
    # the cube pushed 5 cm: the patient plan's approach point moves with it
    u.data.qpos[u.scene.object_qpos] += 0.05
    u.forward()
    expert.act(obs)
    cube = u.scene.object_pose(u.data)[:3]
    np.testing.assert_allclose(expert.plan[0].pos[:2], cube[:2], atol=1e-9)
    expert._k = 3  # lifting, with no cube between the fingers: approach it again, open
    assert expert.act(obs)[7] == 1.0 and expert._k == 0
    expert = make_expert(env)
    expert.patient = True
    for seed in range(3):
        info, _ = run_episode(env, expert, seed)
        assert info["is_success"], (seed, expert.result)
