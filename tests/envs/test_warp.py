"""The MuJoCo Warp backend on warp's CPU device: per-world designs, kinematic parity with C MuJoCo,
the ray-cast onboard image against the GL one, the batched API and the reach expert.

Warp compiles its kernels on first use (~2 min on a fresh machine, cached afterwards under the
user's warp cache); every test here shares one compiled process.
"""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import morphgym
from morphgym import ActionError, EnvConfigError, Morphology, make_expert
from morphgym.mjcf import build_model

pytest.importorskip("mujoco_warp", reason="the warp extra (pip install 'morphgym[warp]')")
from morphgym.warp import BatchedMorphEnv, DesignBatch, design_fields

N = 8
SEED = 300
# Warp computes in float32: body positions ~1 m from the origin carry ~1e-7 m per operation, and
# the arm's chain of nine bodies accumulates up to 1.0e-6 m (measured over 8 designs × 4 tasks).
POSE_TOL = 2e-6  # [m]
QUAT_TOL = 1e-6


@pytest.fixture(scope="module", params=morphgym.TASKS)
def batch(request: pytest.FixtureRequest) -> BatchedMorphEnv:
    env = BatchedMorphEnv(request.param, N, morph="random", image_size=32, device="cpu")
    env.reset(seed=SEED)
    yield env
    env.close()


def _c_kinematics(task: str, morph: Morphology, qpos: np.ndarray, mocap: tuple) -> mujoco.MjData:
    model = build_model(morph, task)
    data = mujoco.MjData(model)
    data.qpos[:] = qpos
    data.mocap_pos[:], data.mocap_quat[:] = mocap
    mujoco.mj_kinematics(model, data)
    return data


def _check_poses(env: BatchedMorphEnv) -> None:
    d = env.data
    xpos, xquat = d.xpos.numpy(), d.xquat.numpy()
    site = d.site_xpos.numpy()
    qpos, mpos, mquat = d.qpos.numpy(), d.mocap_pos.numpy(), d.mocap_quat.numpy()
    ee = env.hosts[0].scene.ee_site
    for w in range(env.num_envs):
        ref = _c_kinematics(env.task_name, env.batch.designs[w], qpos[w], (mpos[w], mquat[w]))
        assert np.abs(xpos[w] - ref.xpos).max() < POSE_TOL, w
        quat_err = np.minimum(np.abs(xquat[w] - ref.xquat), np.abs(xquat[w] + ref.xquat))
        assert quat_err.max() < QUAT_TOL, w
        assert np.abs(site[w, ee] - ref.site_xpos[ee]).max() < POSE_TOL, w


def test_designs_differ_in_batched_fields_only() -> None:
    for task in morphgym.TASKS:
        fields = design_fields(task)
        assert {"body_pos", "geom_size", "body_mass", "site_pos"} <= set(fields)
    batch = DesignBatch("pick", 3, device="cpu")
    rng = np.random.default_rng(0)
    designs = [Morphology.sample(rng) for _ in range(3)]
    batch.set_designs([0, 1, 2], designs)  # rows of the one device model rewritten
    rows = batch.model.body_pos.numpy()
    for w, m in enumerate(designs):
        np.testing.assert_allclose(rows[w], build_model(m, "pick").body_pos, rtol=1e-6, atol=1e-7)
    with pytest.raises(EnvConfigError, match="world 5 is outside"):
        batch.set_designs([5], designs[:1])


def test_reset_matches_morphenv_and_kinematics_match_c(batch: BatchedMorphEnv) -> None:
    """World i reset with seed SEED + i starts where MorphEnv does; the device's kinematics equal
    C MuJoCo's at the same state, after the reset and after 20 random steps."""
    env_id = morphgym.ENV_IDS[batch.task_name]
    qpos = batch.data.qpos.numpy()
    for w in range(N):
        ref = gym.make(env_id, morph="random", image_size=32).unwrapped
        ref.reset_state(seed=SEED + w)
        assert ref.morph == batch.batch.designs[w]
        np.testing.assert_allclose(qpos[w], ref.data.qpos, atol=1e-6)
        ref.close()
    _check_poses(batch)
    rng = np.random.default_rng(1)
    for _ in range(20):
        batch.step(
            rng.uniform(batch.single_action_space.low, batch.single_action_space.high, (N, 8))
        )
    assert not np.isnan(batch.data.qpos.numpy()).any()
    _check_poses(batch)


def _marker_pixels(image: np.ndarray) -> dict[str, int]:
    """Pixel counts of the goal marker (green) and the hand's markers (yellow palm, red and blue
    fingers) in an (S, S, 3) uint8 image."""
    r, g, b = (image[..., k].astype(int) for k in range(3))
    return {
        "goal": int(((g > r + 60) & (g > b + 40)).sum()),
        "palm": int(((r > 170) & (g > 140) & (b < 90)).sum()),
        "red": int(((r > 150) & (g < 70) & (b < 70)).sum()),
        "blue": int(((b > 150) & (r < 80) & (g < 140)).sum()),
    }


def test_onboard_image_against_gl() -> None:
    """The ray-cast image of every world against the GL image of the same state: mean absolute
    difference measured 9–16 /255 at 64² (lighting and edges differ; no shadows in either); every
    marker the GL image shows, the warp image shows too."""
    env = BatchedMorphEnv("reach", N, morph="random", image_size=64, device="cpu")
    obs, _ = env.reset(seed=SEED)
    diffs = []
    for w in range(N):
        ref = gym.make("MorphReach-v0", morph="random", image_size=64)
        gl, _ = ref.reset(seed=SEED + w)
        ours = obs["image"][w]
        diffs.append(float(np.abs(ours.astype(int) - gl["image"].astype(int)).mean()))
        seen_gl, seen_warp = _marker_pixels(gl["image"]), _marker_pixels(ours)
        for marker, count in seen_gl.items():
            if count >= 10:
                assert seen_warp[marker] >= 3, (w, marker, seen_gl, seen_warp)
        ref.close()
    assert np.mean(diffs) < 18.0, diffs
    assert max(diffs) < 25.0, diffs
    env.close()


def test_batched_api_errors_and_autoreset() -> None:
    env = BatchedMorphEnv("reach", 2, image_size=16, device="cpu", max_episode_steps=2)
    obs, info = env.reset(seed=0)
    assert obs["image"].shape == (2, 16, 16, 3) and obs["image"].dtype == np.uint8
    assert obs["privileged"]["ee"].shape == (2, 9)
    np.testing.assert_array_equal(info["morph"], np.zeros((2, 7)))
    with pytest.raises(ActionError, match=r"shape \(2, 8\)"):
        env.step(np.zeros((3, 8)))
    bad = np.zeros((2, 8))
    bad[1, 2] = np.nan
    with pytest.raises(ActionError, match=r"worlds \[1\]"):
        env.step(bad)
    with pytest.raises(EnvConfigError, match="3 designs given for 2 worlds"):
        BatchedMorphEnv("reach", 2, morph=[None, None, None], device="cpu")
    hold = np.tile([0, 0, 0, 1, 0, 0, 0, 1.0], (2, 1))
    env.step(hold)
    _, _, terminated, truncated, _ = env.step(hold)
    assert truncated.all() and not terminated.any()
    goal_before = obs["goal"].copy()
    obs, _, terminated, truncated, _ = env.step(hold)  # the next step restarts both worlds
    assert not truncated.any() and (env.elapsed == 0).all()
    assert not np.array_equal(obs["goal"], goal_before)
    env.close()
    # device_images: the device's own uint8 array, which torch shares without a copy
    import torch  # noqa: F401 - warp.to_torch needs it
    import warp

    on_device = BatchedMorphEnv("reach", 2, image_size=16, device="cpu", device_images=True)
    image = on_device.reset(seed=0)[0]["image"]
    assert isinstance(image, warp.array) and image.shape == (2, 16, 16, 3)
    tensor = warp.to_torch(image)
    assert tensor.data_ptr() == image.ptr
    np.testing.assert_array_equal(tensor.numpy(), BatchedMorphEnv(
        "reach", 2, image_size=16, device="cpu").reset(seed=0)[0]["image"])  # fmt: skip


def test_batched_ik_equals_minks_qp(batch: BatchedMorphEnv) -> None:
    """The batched IK step gives mink's joint targets (the C controller, same anchor, same
    action) for random displacements and turns up to 0.3 rad, joint and speed limits included;
    measured 1e-7 rad. mink's collision constraint is the one term it lacks (inactive here: the
    worlds' arms are clear of the obstacles after a reset and 20 random steps)."""
    rng = np.random.default_rng(2)
    ee, quat, anchors, axes = batch._command_kinematics()
    measured = batch.data.qpos.numpy()[:, batch._arm_qpos].astype(np.float64)
    for _ in range(3):
        dpos = rng.uniform(-0.04, 0.04, (N, 3))
        axis = rng.normal(size=(N, 3))
        axis /= np.linalg.norm(axis, axis=1, keepdims=True)
        half = rng.uniform(0.0, 0.15, (N, 1))
        drot = np.concatenate([np.cos(half), np.sin(half) * axis], axis=1)
        ours = batch.ik.step(batch.q_cmd, measured, ee, quat, anchors, axes, dpos, drot)
        for w, host in enumerate(batch.hosts):
            controller = host.controller
            controller.q_cmd = batch.q_cmd[w].copy()
            limits = controller.limits
            controller.limits = limits[:2]  # joint and speed limits: what the batched step has
            try:
                theirs = controller.step(host.data, dpos[w], drot[w])
            finally:
                controller.limits = limits
            np.testing.assert_allclose(ours[w], theirs, atol=1e-6)


def test_reading_the_device_state_leaves_it_alone(batch: BatchedMorphEnv) -> None:
    """On warp's CPU device ``numpy()`` views the device memory: the controller's kinematics of
    the commanded arm once wrote the command into the simulated arm (which broke every grasp)."""
    before = batch.data.qpos.numpy().copy()
    batch.q_cmd += 0.1
    batch._command_kinematics()
    batch.render_onboard()
    batch.q_cmd -= 0.1
    np.testing.assert_array_equal(batch.data.qpos.numpy(), before)


@pytest.mark.slow
@pytest.mark.parametrize("task, worlds", [("reach", N), ("pick", 4)])
def test_expert_on_warp_succeeds_on_the_human_design(task: str, worlds: int) -> None:
    """The C backend's experts, unchanged, drive the batched IK: on the human design they succeed
    in every seeded episode (C MuJoCo with mink: ≥ 0.95); pick's grasp holds the cube."""
    env = BatchedMorphEnv(task, worlds, image_size=16, device="cpu")
    env.reset(seed=SEED)
    experts = [make_expert(host) for host in env.hosts]
    for expert in experts:
        expert.reset()
    succeeded = np.zeros(worlds, dtype=bool)
    for _ in range(150):
        actions = np.stack([x.act() for x in experts])
        _, _, terminated, _, _ = env.step(actions)
        succeeded |= terminated
        if succeeded.all():
            break
    assert succeeded.all(), succeeded
    env.close()
