"""MJCF generation and the geometry contract."""

import mujoco
import numpy as np
import pytest

from morphgym import BASE_LENGTHS, DELTA_RANGES, LINKS, Morphology, build_mjcf

EXTREMES = [Morphology.human(), Morphology.minimum(), Morphology.maximum()] + [
    Morphology(**{link: DELTA_RANGES[link][side]}) for link in LINKS for side in (0, 1)
]


def link_lengths(xml: str) -> np.ndarray:
    """Lengths of the 7 links measured on the compiled model with all joints at zero."""
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    data.qpos[:] = 0.0  # the object's free joint is irrelevant to the robot chain
    mujoco.mj_kinematics(model, data)
    points = [data.xpos[model.body(link).id] for link in LINKS] + [
        data.site_xpos[model.site("ee").id]
    ]
    return np.array([np.linalg.norm(points[k + 1] - points[k]) for k in range(len(LINKS))])


@pytest.mark.parametrize("morph", EXTREMES, ids=lambda m: str(np.round(m.to_array(), 2)))
def test_geometry_contract(morph):
    """Each link's length is its base length plus its delta, to 1e-6 m, at both ends of every range."""
    expected = np.array([BASE_LENGTHS[k] + getattr(morph, k) for k in LINKS])
    np.testing.assert_allclose(link_lengths(build_mjcf(morph, "reach")), expected, atol=1e-6)


@pytest.mark.parametrize("k", range(len(LINKS)))
def test_delta_changes_only_its_link(k):
    """Changing delta k by d changes length k by d and no other length."""
    base = Morphology.human().to_array()
    lo, hi = DELTA_RANGES[LINKS[k]]
    changed = base.copy()
    changed[k] = hi if hi != 0 else lo
    diff = link_lengths(build_mjcf(changed, "pick")) - link_lengths(build_mjcf(base, "pick"))
    expected = np.zeros(7)
    expected[k] = changed[k] - base[k]
    np.testing.assert_allclose(diff, expected, atol=1e-6)


@pytest.mark.parametrize("task", ["reach", "pick", "place", "close"])
def test_named_elements_exist(task):
    """The XML compiles on its own and names the bodies, site and cameras of the contract."""
    model = mujoco.MjModel.from_xml_string(build_mjcf(None, task))
    for link in LINKS:
        model.body(link)
    model.site("ee")
    model.camera("onboard")
    model.camera("overview")
    assert model.nu == 9  # 7 arm servos + 2 fingers
    assert model.body(model.cam_bodyid[model.camera("onboard").id]).name == "head"


def test_unknown_task_lists_valid():
    """An unknown task name raises ValueError listing the valid tasks."""
    with pytest.raises(ValueError, match=r"unknown task 'stack'.*reach"):
        build_mjcf(None, "stack")


def test_no_self_contact_in_zero_pose():
    """No two robot geoms touch in the zero pose of the human, all-min and all-max designs."""
    robot = {"base", "torso", "head", *LINKS, "finger_left", "finger_right"}
    for morph in EXTREMES[:3]:
        model = mujoco.MjModel.from_xml_string(build_mjcf(morph, "pick"))
        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)
        bodies = [
            {model.body(model.geom_bodyid[g]).name for g in (c.geom1, c.geom2)}
            for c in data.contact
        ]
        assert not [b for b in bodies if b <= robot], bodies
