"""The camera mount as part of the design (beyond the paper): today's mount unchanged bit for bit,
the mount's deltas validated like the links', moved in the MJCF, drawn by "random" when asked,
and in the morph observation."""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np
import pytest

from morphgym import EnvConfigError, Morphology, MorphologyError, build_model, mjcf_sha1
from morphgym import constants as C

# SHA-1 of the MJCF before the camera joined the design (e5b91c7): today's mount must produce it.
PINNED_SHA1 = {
    ("human", "reach"): "6c3f7fd074ee7b15df574e6cb8a2b6823e1ad50e",
    ("human", "pick"): "eb0df485665570f0108a11d0961f7ff244839bc3",
    ("mixed", "reach"): "e38b1c0fb18c716b28b6e8fe4477d4c3e64ab335",
    ("mixed", "close"): "da392a64b91e6bc3c8badbaaef39e934ba3485b7",
}
DESIGNS = {"human": Morphology.human(), "mixed": Morphology(torso=0.1, bicep=0.2, wrist=0.05)}


@pytest.mark.parametrize(("name", "task"), sorted(PINNED_SHA1))
def test_todays_mount_is_unchanged(name: str, task: str) -> None:
    """A design on today's mount has the MJCF (so the model and every image) it had before."""
    assert mjcf_sha1(DESIGNS[name], task) == PINNED_SHA1[name, task]
    explicit = DESIGNS[name].replace(camera_forward=0.0, camera_height=0.0, camera_pitch=0.0)
    assert mjcf_sha1(explicit, task) == PINNED_SHA1[name, task]


def test_default_mount_renders_bit_identically_with_camera_design() -> None:
    plain = gym.make("MorphReach-v0", image_size=32)
    flagged = gym.make("MorphReach-v0", image_size=32, camera_design=True)
    a, _ = plain.reset(seed=4)
    b, info = flagged.reset(seed=4)
    np.testing.assert_array_equal(a["image"], b["image"])
    assert b["morph"].shape == (10,) and not b["morph"].any() and info["morph"].shape == (10,)
    assert a["morph"].shape == (7,)


def test_mount_deltas_move_the_camera() -> None:
    moved = Morphology(camera_forward=0.05, camera_height=0.1, camera_pitch=0.2)
    base = build_model(Morphology.human(), "pick").camera("onboard")
    cam = build_model(moved, "pick").camera("onboard")
    np.testing.assert_allclose(cam.pos - base.pos, [0.05, 0.0, 0.1], atol=1e-9)
    q = np.zeros(4)
    mujoco.mju_mulQuat(q, cam.quat, np.array([base.quat[0], *-base.quat[1:]]))
    assert 2 * np.arccos(min(1.0, abs(q[0]))) == pytest.approx(0.2, abs=1e-6)
    env = gym.make("MorphPick-v0", morph=moved, image_size=32, camera_design=True)
    obs, _ = env.reset(seed=0)
    np.testing.assert_allclose(obs["morph"][7:], [0.05, 0.1, 0.2], atol=1e-7)
    plain, _ = gym.make("MorphPick-v0", image_size=32).reset(seed=0)
    assert np.abs(obs["image"].astype(int) - plain["image"].astype(int)).mean() > 5


def test_bad_mount_values_are_refused_like_bad_links() -> None:
    with pytest.raises(MorphologyError, match=r"camera_height delta 0\.5 is outside its range"):
        Morphology(camera_height=0.5)
    with pytest.raises(
        MorphologyError, match=r"camera_pitch delta .* \[-0\.436332, 0\.436332\] rad"
    ):
        Morphology(camera_pitch=1.0)
    with pytest.raises(MorphologyError, match="camera_forward delta must be a number"):
        Morphology(camera_forward="far")  # type: ignore[arg-type]
    with pytest.raises(MorphologyError, match="camera mount's"):
        Morphology.from_any({"camera_zoom": 1.0})
    with pytest.raises(MorphologyError, match=r"needs 7 deltas .* or 10"):
        Morphology.from_any([0.0] * 8)
    ten = Morphology.from_any([0.0] * 7 + [0.01, 0.02, 0.03])
    assert ten.design_dict()["camera_pitch"] == 0.03 and ten.to_array().shape == (7,)
    assert Morphology.from_any(ten.design_dict()) == ten
    with pytest.raises(EnvConfigError, match="camera_design=True"):
        gym.make("MorphReach-v0", morph=ten)


def test_random_draws_the_mount_only_when_asked() -> None:
    links = Morphology.sample(np.random.default_rng(5))
    both = Morphology.sample(np.random.default_rng(5), camera=True)
    np.testing.assert_array_equal(links.to_array(), both.to_array())  # the same link draws
    assert links.default_camera and not both.default_camera
    for name, (lo, hi) in C.CAMERA_RANGES.items():
        assert lo <= getattr(both, name) <= hi
    env = gym.make("MorphReach-v0", morph="random", image_size=16, camera_design=True)
    mounts = {tuple(env.reset(seed=s)[0]["morph"][7:]) for s in range(3)}
    assert len(mounts) == 3
    plain = gym.make("MorphReach-v0", morph="random", image_size=16)
    assert plain.unwrapped.reset(seed=0)[0]["morph"].shape == (7,)
    assert plain.unwrapped.morph.default_camera


def test_magic_inspect_shows_the_mount(tmp_path) -> None:
    from morphgym.inspection import InspectConfig, inspect

    cfg = InspectConfig(
        morph='{"camera_pitch": 0.2, "camera_height": 0.1}', out=tmp_path, episodes=1,
        reach_points=3, image_size=32,
    )  # fmt: skip
    sheet = inspect(cfg)
    assert sheet["camera"]["pitch_deg"] == pytest.approx(np.degrees(C.CAMERA_PITCH + 0.2))
    assert sheet["camera"]["offset_m"][2] == pytest.approx(0.1)
    assert "moved from today's mount" in (tmp_path / "sheet.md").read_text()
