"""Camera designs on the MuJoCo Warp backend (2026-12-21), on warp's CPU device: every world's camera
where C MuJoCo puts it, its ray-cast image against the GL one, the (N, 10) morph observation, the
refusal of a moved camera without ``camera_design`` and a camera-design collection on warp."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from morphgym import EnvConfigError, MorphEnv, Morphology
from morphgym.collect import CollectConfig, collect
from morphgym.dataset import episode_groups, read_shard_attrs, shard_paths
from morphgym.mjcf import build_model
from morphgym.morphology import DESIGN_VARIABLES

pytest.importorskip("mujoco_warp", reason="the warp extra (pip install 'morphgym[warp]')")
from morphgym.warp import BatchedMorphEnv, design_fields

SEED = 300
POSE_TOL = 2e-6  # [m], the float32 bound of tests/envs/test_warp.py's kinematics
MAT_TOL = 1e-6  # per entry of the camera's rotation matrix
LINKS = Morphology.sample(np.random.default_rng(5))
MOVED = LINKS.replace(camera_forward=0.05, camera_height=0.1, camera_pitch=0.3)
# Worlds 0 and 1: the same links and start, today's mount and a moved one; 2 and 3 drawn.
rng = np.random.default_rng(6)
DESIGNS = [LINKS, MOVED, Morphology.sample(rng, camera=True), Morphology.sample(rng, camera=True)]
SEEDS = [SEED, SEED, SEED + 2, SEED + 3]


@pytest.fixture(scope="module")
def env() -> BatchedMorphEnv:
    batched = BatchedMorphEnv("reach", 4, morph=DESIGNS, image_size=64, device="cpu",
                              camera_design=True)  # fmt: skip
    batched.reset(seed=SEEDS)
    yield batched
    batched.close()


def _c_camera(morph: Morphology, qpos: np.ndarray, mocap: tuple) -> tuple[np.ndarray, np.ndarray]:
    """The onboard camera's position and (3, 3) orientation in C MuJoCo at ``qpos``."""
    model = build_model(morph, "reach")
    data = mujoco.MjData(model)
    data.qpos[:] = qpos
    data.mocap_pos[:], data.mocap_quat[:] = mocap
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    mujoco.mj_camlight(model, data)
    cam = model.camera("onboard").id
    return data.cam_xpos[cam], data.cam_xmat[cam].reshape(3, 3)


def _check_cameras(env: BatchedMorphEnv) -> None:
    d = env.data
    cam = env.batch.template.camera("onboard").id
    xpos, xmat = d.cam_xpos.numpy()[:, cam], d.cam_xmat.numpy()[:, cam]
    qpos, mpos, mquat = d.qpos.numpy(), d.mocap_pos.numpy(), d.mocap_quat.numpy()
    for w, morph in enumerate(DESIGNS):
        ref_pos, ref_mat = _c_camera(morph, qpos[w], (mpos[w], mquat[w]))
        assert np.abs(xpos[w] - ref_pos).max() < POSE_TOL, w
        assert np.abs(xmat[w] - ref_mat).max() < MAT_TOL, w


def test_each_world_sees_from_its_own_mount(env: BatchedMorphEnv) -> None:
    """The camera's model fields are batched, and every world's onboard camera pose equals C
    MuJoCo's for its design and mount, after the reset (MorphEnv's start) and after 5 steps."""
    assert {"cam_pos", "cam_quat", "cam_pos0", "cam_poscom0", "cam_mat0"} <= set(
        design_fields("reach")
    )
    cam = env.batch.template.camera("onboard").id
    for w, morph in enumerate(DESIGNS):
        ref = MorphEnv("reach", morph=morph, image_size=16, camera_design=True)
        ref.reset_state(seed=SEEDS[w])
        np.testing.assert_allclose(env.data.cam_xpos.numpy()[w, cam], ref.data.cam_xpos[cam],
                                   atol=POSE_TOL)  # fmt: skip
        ref.close()
    _check_cameras(env)
    assert (
        np.abs(env.data.cam_xpos.numpy()[0, cam] - env.data.cam_xpos.numpy()[1, cam]).max() > 0.05
    )
    actions = np.random.default_rng(1).uniform(
        env.single_action_space.low, env.single_action_space.high, (5, 4, 8)
    )
    for a in actions:
        env.step(a)
    _check_cameras(env)


def test_moved_camera_image_against_gl() -> None:
    """Each world's ray-cast image against the GL image of the same design, mount and start
    (test_warp.py's bound: mean absolute difference < 18 /255 on average, < 25 each); the moved
    mount's image differs from today's mount's of the same links and start by far more."""
    batched = BatchedMorphEnv("reach", 4, morph=DESIGNS, image_size=64, device="cpu",
                              camera_design=True)  # fmt: skip
    images = batched.reset(seed=SEEDS)[0]["image"].astype(int)
    batched.close()
    diffs = []
    for w, morph in enumerate(DESIGNS):
        ref = MorphEnv("reach", morph=morph, image_size=64, camera_design=True)
        gl = ref.reset(seed=SEEDS[w])[0]["image"].astype(int)
        diffs.append(float(np.abs(images[w] - gl).mean()))
        ref.close()
    assert np.mean(diffs) < 18.0, diffs
    assert max(diffs) < 25.0, diffs
    moved = float(np.abs(images[1] - images[0]).mean())
    assert moved > 2 * max(diffs[:2]), (moved, diffs)


def test_morph_observation_holds_the_mount(env: BatchedMorphEnv) -> None:
    """``morph`` is (N, 10), each world's the design vector of its host shadow; so is ``morphs()``."""
    obs = env._observe(np.arange(env.num_envs))
    assert obs["morph"].shape == (4, 10) and env.single_observation_space["morph"].shape == (10,)
    for w, host in enumerate(env.hosts):
        np.testing.assert_array_equal(obs["morph"][w], host._morph_obs)
    np.testing.assert_array_equal(env.morphs(), np.stack([m.design_array() for m in DESIGNS]))


def test_moved_camera_without_the_flag_is_refused() -> None:
    with pytest.raises(EnvConfigError, match="camera_design=True"):
        BatchedMorphEnv("reach", 2, morph=[LINKS, MOVED], device="cpu")


def test_collect_camera_designs_on_warp(tmp_path) -> None:
    """``magic collect --backend warp --camera-design``: shards with ten design variables, a
    (10,) morph per step, and each attempt's design that of the process backend's attempt."""
    data = tmp_path / "data"
    collect(CollectConfig(task="reach", episodes=2, backend="warp", device="cpu", unit_size=2,
                          image_size=16, camera_design=True, out=data))  # fmt: skip
    attrs = read_shard_attrs(shard_paths(data)[0])
    assert attrs["design_variables"] == list(DESIGN_VARIABLES)
    for attempt in attrs["attempts"]:
        ref = MorphEnv("reach", morph="random", image_size=16, camera_design=True)
        ref.reset_state(seed=attempt["seed"])
        np.testing.assert_allclose(attempt["morph"], ref.morph.design_array())
        ref.close()
    kept = 0
    for g in episode_groups(data):
        assert g["obs/morph"].shape[1] == 10 and len(g.attrs["morph"]) == 10
        np.testing.assert_allclose(g["obs/morph"][0], g.attrs["morph"], atol=1e-6)
        kept += 1
    assert kept == 2
