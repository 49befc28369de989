"""The four envs against the environment contract of docs/contracts.md."""

import os

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import morphgym
from morphgym import ENV_IDS, Morphology
from morphgym.spatial import mat_to_quat

DESIGNS = {"human": Morphology.human(), "min": Morphology.minimum(), "max": Morphology.maximum()}


def make(task="pick", **kwargs):
    kwargs.setdefault("image_size", 48)
    return gym.make(ENV_IDS[task], **kwargs)


def still_action(finger=1.0):
    return np.array([0, 0, 0, 1, 0, 0, 0, finger], dtype=np.float32)


def test_registry():
    """import morphgym registers the four ids with a 200-step limit."""
    for env_id in ("MorphReach-v0", "MorphPick-v0", "MorphPlace-v0", "MorphClose-v0"):
        assert gym.spec(env_id).max_episode_steps == 200


@pytest.mark.parametrize("design", DESIGNS)
@pytest.mark.parametrize("task", ENV_IDS)
def test_check_env(task, design):
    """gymnasium's env checker passes for every task at the human, all-min and all-max designs."""
    env = make(task, morph=DESIGNS[design], render_mode="rgb_array")
    check_env(env.unwrapped)
    env.close()


@pytest.mark.parametrize("task", ENV_IDS)
def test_privileged_is_ground_truth(task):
    """Privileged values equal the simulator's data after a few steps."""
    env = make(task)
    env.reset(seed=1)
    for _ in range(3):
        obs, *_ = env.step(env.action_space.sample())
    u = env.unwrapped
    m, d, p = u.model, u.data, obs["privileged"]
    arm = [d.qpos[m.jnt_qposadr[m.joint(n).id]] for n in morphgym.constants.ARM_JOINT_NAMES]
    fingers = [d.qpos[m.jnt_qposadr[m.joint(f"finger_{s}").id]] for s in ("left", "right")]
    np.testing.assert_allclose(p["joints"], [*arm, sum(fingers)], atol=1e-6)
    ee = m.site("ee").id
    np.testing.assert_allclose(p["ee"][:3], d.site_xpos[ee], atol=1e-6)
    np.testing.assert_allclose(p["ee"][3:7], mat_to_quat(d.site_xmat[ee]), atol=1e-6)
    np.testing.assert_allclose(p["ee"][7:], fingers, atol=1e-6)
    np.testing.assert_allclose(p["object"][:3], d.xpos[m.body("object").id], atol=1e-6)
    np.testing.assert_allclose(
        np.abs(p["object"][3:]), np.abs(d.xquat[m.body("object").id]), atol=1e-6
    )
    doors = [d.qpos[m.jnt_qposadr[m.joint(f"door_{n}_hinge").id]] for n in ("left", "right")]
    np.testing.assert_allclose(p["cabinet"], doors, atol=1e-6)
    dist = np.linalg.norm(d.site_xpos[ee] - d.xpos[m.body("object").id])
    np.testing.assert_allclose(p["contact"][1], dist, atol=1e-6)
    assert obs["task"].argmax() == morphgym.TASKS.index(task)


def test_ee_cmd_is_the_pose_the_action_displaces():
    """`ee_cmd` moves by each action's displacement (the command), while the measured hand lags it:
    the hidden state that made π_P stall on close (docs/architecture.md)."""
    env = make("reach")
    obs, _ = env.reset(seed=0)
    action = np.array([0.02, 0, 0, 1, 0, 0, 0, 1], dtype=np.float32)
    for _ in range(5):
        before = obs["privileged"]["ee_cmd"].copy()
        obs, *_ = env.step(action)
        after, ee = obs["privileged"]["ee_cmd"], obs["privileged"]["ee"]
        np.testing.assert_allclose(after[:3] - before[:3], action[:3], atol=1.5e-3)
        assert np.linalg.norm(after[3:]) == pytest.approx(1.0, abs=1e-5)
    assert np.linalg.norm(after[:3] - ee[:3]) > 3e-3  # the hand is behind its command


def test_place_starts_holding_and_contact_flag():
    """Place starts with the fingers on the object, and the contact flag says so."""
    obs, _ = make("place").reset(seed=0)
    assert obs["privileged"]["contact"][0] == 1.0
    assert obs["privileged"]["contact"][1] < 0.03


def test_place_succeeds_only_once_the_released_cube_stays():
    """The expert's release: success comes more than ``hold_steps`` steps after the fingers let go
    of the cube inside the cabinet, so the demonstration holds that many open-fingers labels."""
    import morphgym
    from morphgym.tasks.place import PlaceTask

    env = make("place")
    obs, info = env.reset(seed=3)
    expert = morphgym.make_expert(env)
    expert.reset(obs, info)
    released = None
    for step in range(200):
        action = expert.act(obs)
        obs, _, terminated, truncated, info = env.step(action)
        terms = info["terms"]
        if released is None and terms["object_inside"] and not terms["touching"]:
            released = step
        if terminated or truncated:
            break
    assert info["is_success"] and released is not None
    assert step - released == PlaceTask.hold_steps == 10
    assert info["terms"]["held_steps"] == PlaceTask.hold_steps + 1


def test_reach_goal_in_observation():
    """Reach puts the goal pose in obs['goal']; the other tasks leave it zero."""
    env = make("reach")
    obs, _ = env.reset(seed=2)
    np.testing.assert_allclose(obs["goal"], obs["privileged"]["ee_goal"])
    np.testing.assert_allclose(env.unwrapped.data.mocap_pos[0], obs["goal"][:3], atol=1e-6)
    obs, _ = make("pick").reset(seed=2)
    assert not obs["goal"].any()


def test_arm_in_front_of_camera_changes_image():
    """Raising the arm into the onboard camera's view occludes a large part of the image."""
    env = make("pick", image_size=64)
    env.reset(seed=0)
    u = env.unwrapped
    clear = u._observe()["image"].astype(int)
    # Shoulder pan towards the centre line and the arm raised in front of the head.
    q = np.array([0.6, -0.5, 0.0, 0.3, 0.0, 0.0, 0.0])
    u.data.qpos[u.scene.arm_qpos] = q
    u.forward()
    occluded = u._observe()["image"].astype(int)
    changed = np.mean(np.abs(clear - occluded).sum(axis=-1) > 30)
    assert changed > 0.15, changed


def test_same_seed_same_episode_bit_for_bit():
    """The same seed and actions give identical observations, rewards and infos."""
    actions = np.random.default_rng(0).uniform(-1, 1, size=(15, 8)).astype(np.float32)

    def rollout(seed):
        env = make("pick", morph="random")
        obs, _ = env.reset(seed=seed)
        out = [obs["image"].copy(), obs["privileged"]["joints"].copy()]
        for a in actions:
            obs, r, *_ = env.step(a)
            out += [obs["image"].copy(), obs["privileged"]["ee"].copy(), np.array(r)]
        return out

    a, b, c = rollout(5), rollout(5), rollout(6)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    assert not all(np.array_equal(x, y) for x, y in zip(a, c))


def test_random_morph_and_switching():
    """morph='random' draws a new design per reset; reset options switch to a given one."""
    env = make("reach", morph="random")
    obs1, _ = env.reset(seed=0)
    obs2, _ = env.reset()
    assert not np.allclose(obs1["morph"], obs2["morph"])
    np.testing.assert_allclose(obs2["morph"], env.unwrapped.morph.to_array(), atol=1e-6)
    obs3, _ = env.reset(options={"morph": Morphology(bicep=0.3)})
    assert obs3["morph"][2] == pytest.approx(0.3)
    bicep_length = morphgym.BASE_LENGTHS["bicep"] + 0.3
    assert env.unwrapped.model.body("elbow").pos[0] == pytest.approx(bicep_length)
    obs4, _ = env.reset()
    assert obs4["morph"][2] == pytest.approx(0.3)  # a fixed design stays after the switch


def test_ik_keeps_gripper_above_table():
    """Driving the ee down into the table: collision avoidance stops it at the surface."""
    env = make("pick")
    env.reset(seed=3)
    push = np.array([0, 0, -0.04, 1, 0, 0, 0, 1], dtype=np.float32)
    for _ in range(40):
        env.step(push)
    u = env.unwrapped
    tips = [u.data.geom_xpos[u.model.geom(f"finger_{s}_pad").id][2] for s in ("left", "right")]
    assert min(tips) > morphgym.constants.TABLE_HEIGHT, tips


def test_zero_action_holds_still():
    """A zero displacement keeps the ee where it is (the servos hold the commanded pose)."""
    env = make("place")
    obs0, _ = env.reset(seed=4)
    for _ in range(20):
        obs, *_ = env.step(still_action(0.0))
    np.testing.assert_allclose(obs["privileged"]["ee"][:3], obs0["privileged"]["ee"][:3], atol=0.01)


def test_actions_are_clipped():
    """Finite actions outside the bounds act like the clipped action."""
    big = np.array([5, -5, 5, 1, 0, 0, 0, 7], dtype=np.float32)
    env = make("reach")
    env.reset(seed=0)
    a = env.step(big)[0]["privileged"]["ee"]
    env.reset(seed=0)
    b = env.step(np.clip(big, env.action_space.low, env.action_space.high))[0]["privileged"]["ee"]
    np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize(
    ("action", "match"),
    [
        (np.full(8, np.nan), "NaN or inf"),
        (np.array([0, 0, np.inf, 1, 0, 0, 0, 1]), "NaN or inf"),
        (np.zeros(7), r"shape \(8,\)"),
        (np.zeros((2, 8)), r"shape \(8,\)"),
    ],
)
def test_bad_actions(action, match):
    """Actions with NaN/inf or the wrong shape raise ValueError saying what is expected."""
    env = make("reach")
    env.reset(seed=0)
    with pytest.raises(ValueError, match=match):
        env.step(action)


def test_bad_constructor_arguments():
    """Unknown keywords, bad image sizes and bad designs raise clear errors."""
    with pytest.raises(TypeError, match=r"unknown keyword argument\(s\) \['camera'\]"):
        make("reach", camera="head")
    with pytest.raises(ValueError, match=r"image_size 8 is outside \[16, 1024\]"):
        make("reach", image_size=8)
    with pytest.raises(TypeError, match="image_size must be an int"):
        make("reach", image_size=64.0)
    with pytest.raises(ValueError, match=r"bicep delta 0.9 is outside its range \[-0.05, 0.4\]"):
        make("reach", morph={"bicep": 0.9})
    with pytest.raises(ValueError, match="'randm' is not a design"):
        make("reach", morph="randm")
    with pytest.raises(ValueError, match="unknown reset option"):
        make("reach").reset(options={"design": 1})


def test_unstable_simulation_truncates():
    """A blown-up state ends the episode with truncated=True, sim_unstable and finite obs."""
    env = make("pick")
    env.reset(seed=0)
    u = env.unwrapped
    u.data.qvel[:] = 1e12
    obs, _, terminated, truncated, info = env.step(still_action())
    assert truncated and not terminated and info["sim_unstable"]
    assert all(np.all(np.isfinite(v)) for v in obs["privileged"].values())


def test_render_and_record_video(tmp_path):
    """render_mode='rgb_array' renders the overview camera and RecordVideo writes an mp4."""
    env = make("reach", render_mode="rgb_array")
    env = gym.wrappers.RecordVideo(
        env, str(tmp_path), episode_trigger=lambda e: True, disable_logger=True
    )
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (480, 640, 3) and frame.std() > 10
    for _ in range(5):
        env.step(still_action())
    env.close()
    assert list(tmp_path.glob("*.mp4"))


def assert_fresh_onboard_render(env, image):
    """``image`` is what a fresh renderer of the env's camera ``onboard`` sees now, bit for bit."""
    u = env.unwrapped
    with mujoco.Renderer(u.model, *image.shape[:2]) as r:
        r.update_scene(u.data, camera="onboard")
        np.testing.assert_array_equal(r.render(), image)


def test_image_size_and_onboard_camera():
    """The image has the requested size and is what camera 'onboard' sees."""
    env = make("close", image_size=40)
    obs, _ = env.reset(seed=0)
    assert obs["image"].shape == (40, 40, 3) and obs["image"].dtype == np.uint8
    assert_fresh_onboard_render(env, obs["image"])


def test_onboard_image_after_a_design_switch():
    """After a design switch the kept GL context renders exactly what a fresh renderer does."""
    env = make("pick", image_size=40)
    env.reset(seed=0)
    obs, _ = env.reset(seed=1, options={"morph": Morphology(torso=0.2, bicep=0.3)})
    assert_fresh_onboard_render(env, obs["image"])


def test_onboard_image_after_a_fork():
    """After a fork the parent's renderer still renders what a fresh one does."""
    env = make("reach", image_size=40)
    env.reset(seed=0)
    pid = os.fork()
    if pid == 0:
        os._exit(0)
    os.waitpid(pid, 0)
    obs, *_ = env.step(still_action())
    assert_fresh_onboard_render(env, obs["image"])
