"""The one episode loop (morphgym.episode): the reach expert's seeded episode at the human design."""

import gymnasium as gym
import numpy as np
import pytest

from morphgym import make_expert
from morphgym.constants import MAX_EPISODE_STEPS
from morphgym.episode import record_episode, rollout

HOLD = np.array([0, 0, 0, 1, 0, 0, 0, 0], dtype=np.float32)  # no move, no turn: never succeeds


@pytest.fixture
def reach():
    env = gym.make("MorphReach-v0", image_size=24)  # the human design
    yield env, make_expert(env)
    env.close()


def by_hand(env, expert, seed):
    """The loop every stage wrote before: the actions and the last step's observation."""
    obs, info = env.reset(seed=seed)
    expert.reset(obs, info)
    actions = []
    while True:
        actions.append(expert.act(obs))
        obs, _, terminated, truncated, _ = env.step(actions[-1])
        if terminated or truncated:
            return np.stack(actions), obs


def test_the_expert_succeeds_and_each_step_is_seen_once(reach):
    """Seed 0: the expert reaches the goal, which terminates the episode; on_reset runs once,
    on_step once a step, and the actions are those of the loop written by hand."""
    env, expert = reach
    resets, steps = [], []
    result = rollout(
        env,
        expert.act,
        0,
        expert=expert,
        on_reset=lambda obs, info: resets.append(info),
        on_step=lambda obs, action, reward, info: steps.append((obs, action, reward, info)),
    )
    assert result.success and result.terminated and not result.truncated
    assert len(resets) == 1 and len(steps) == result.steps < MAX_EPISODE_STEPS
    assert [s[2] for s in steps] == [0.0] * (result.steps - 1) + [1.0]  # the reward: success
    assert steps[-1][3] is result.info
    actions, last = by_hand(env, expert, 0)
    np.testing.assert_array_equal(np.stack([s[1] for s in steps]), actions)
    np.testing.assert_array_equal(steps[-1][0]["image"], last["image"])


def test_truncation_ends_the_episode(reach):
    """An arm that holds still never succeeds: the time limit truncates it."""
    env, _ = reach
    result = rollout(env, lambda obs: HOLD, 0)
    assert result.truncated and not result.terminated and not result.success
    assert result.steps == MAX_EPISODE_STEPS


def test_max_steps_cuts_the_episode(reach):
    env, expert = reach
    result = rollout(env, expert.act, 0, expert=expert, max_steps=5)
    assert result.steps == 5 and not (result.terminated or result.truncated or result.success)
    reset_only = rollout(env, expert.act, 0, expert=expert, max_steps=0)
    assert reset_only.steps == 0 and reset_only.info["is_success"] is False  # the reset's info


def test_record_episode_keeps_the_state_before_each_step(reach):
    """A row a step: the label, the executed action where it differs, and qpos before the step."""
    env, expert = reach
    env.reset(seed=0)
    qpos0 = env.unwrapped.data.qpos.copy()
    episode, result = record_episode(
        env, lambda obs: (expert.act(obs), HOLD), 0, expert=expert, source="expert+noise"
    )
    assert len(episode) == len(episode.executed) == result.steps == MAX_EPISODE_STEPS
    np.testing.assert_array_equal(episode.qpos[0], qpos0)
    np.testing.assert_array_equal(episode.executed[-1], HOLD)
    assert episode.seed == 0 and episode.source == "expert+noise" and not episode.success
    clean, result = record_episode(env, lambda obs: (expert.act(obs), None), 0, expert=expert)
    np.testing.assert_array_equal(np.stack(clean.actions), by_hand(env, expert, 0)[0])
    assert clean.success and clean.executed == [] and clean.source == "expert"
