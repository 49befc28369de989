"""``rotation_action="target"``: the action's quaternion as a world-frame target orientation."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import morphgym
from morphgym import ENV_IDS, EnvConfigError
from morphgym.spatial import quat_angle
from morphgym.task_table import EXPERTS


@pytest.mark.parametrize("task", ["reach", "place"])
def test_expert_waypoint_orientation_moves_the_arm_as_its_delta(task):
    """The expert's waypoint orientation given as a target drives the arm exactly as the expert's
    own turn does in the delta mode, at the task's turn rate (place turns at 0.08 rad, not 0.15)."""
    delta = gym.make(ENV_IDS[task], image_size=16)
    target = gym.make(ENV_IDS[task], image_size=16, rotation_action="target")
    expert = morphgym.make_expert(delta)
    obs, info = delta.reset(seed=5)
    target.reset(seed=5)
    expert.reset(obs, info)
    turned = 0.0
    for _ in range(40):
        action = expert.act(obs)
        turned = max(turned, 2 * float(np.arccos(np.clip(abs(action[3]), 0, 1))))
        as_target = action.copy()
        as_target[3:7] = expert.plan[min(expert._k, len(expert.plan) - 1)].quat
        obs, _, done, _, _ = delta.step(action)
        target.step(as_target)
        np.testing.assert_allclose(target.unwrapped.data.qpos, delta.unwrapped.data.qpos, atol=1e-6)
        if done:
            break
    assert turned > 0.05  # the episode did turn the gripper
    assert target.unwrapped.target_turn == EXPERTS[task].rotation_speed
    delta.close()
    target.close()


def test_target_orientation_is_reached_and_held():
    """A constant target orientation (the reach goal's) and zero motion: the gripper turns at
    most ``target_turn`` a step, reaches the goal orientation and stays; a zero quaternion holds."""
    env = gym.make(ENV_IDS["reach"], image_size=16, rotation_action="target")
    obs, _ = env.reset(seed=2)
    u = env.unwrapped
    goal = obs["goal"][3:]
    start = quat_angle(u.scene.ee_quat(u.data), goal)
    assert start > 0.2  # this seed starts turned away from the goal
    action = np.concatenate([[0, 0, 0], goal, [1.0]]).astype(np.float32)
    turn = u.delta_action(action)
    assert 2 * np.arccos(np.clip(turn[3], -1, 1)) == pytest.approx(u.target_turn, abs=1e-5)
    for _ in range(int(np.ceil(start / u.target_turn)) + 15):
        env.step(action)
    assert quat_angle(u.scene.ee_quat(u.data), goal) < np.radians(3)
    hold = u.delta_action(np.array([0, 0, 0, 0, 0, 0, 0, 1.0]))
    np.testing.assert_allclose(hold[3:7], [1, 0, 0, 0])
    env.close()


def test_bad_rotation_action_is_named():
    with pytest.raises(EnvConfigError, match=r"'absolute'.*'delta', 'target'"):
        gym.make(ENV_IDS["reach"], image_size=16, rotation_action="absolute")
