"""magic inspect: the occlusion measure and the quality sheet."""

import json

import gymnasium as gym
import mujoco
import numpy as np
import pytest

from morphgym import Morphology
from morphgym.inspection import InspectConfig, OcclusionMeter, inspect, reachability


def test_occlusion_meter_sees_the_arm_hide_the_cube():
    """The cube is fully visible with the arm away and partly hidden with the arm in front."""
    env = gym.make("MorphPick-v0", image_size=64).unwrapped
    env.reset(seed=0)
    meter = OcclusionMeter(env.model, 64)
    cube_geom = {env.model.geom("object").id}
    env.writer.set_arm(np.array([-1.2, -1.0, 0.0, 0.5, 0.0, 0.0, 0.0]))  # swung aside and up
    env.forward()
    clear = meter.visible_fraction(env.data, mujoco.mjtObj.mjOBJ_GEOM, cube_geom)
    cube = env.scene.object_pose(env.data)[:3]
    camera = env.data.cam_xpos[env.model.camera("onboard").id]
    between = cube + 0.2 * (camera - cube)  # the hand on the line of sight to the cube
    env.writer.place_arm(between, np.array([0.7071, 0, 0.7071, 0]), home="down")
    env.forward()
    hidden = meter.visible_fraction(env.data, mujoco.mjtObj.mjOBJ_GEOM, cube_geom)
    meter.close()
    assert clear == pytest.approx(1.0) and hidden < 0.8, (clear, hidden)


def test_sheet(tmp_path):
    """The sheet covers every task, reachability and the renders."""
    sheet = inspect(
        InspectConfig(
            morph='{"bicep": 0.1}', out=tmp_path, episodes=1, reach_points=3, image_size=32
        )
    )
    assert set(sheet["tasks"]) == {"reach", "pick", "place", "close"}
    assert sheet["reachability"] == 1.0  # a longer bicep still reaches the 3 workspace points
    assert json.loads((tmp_path / "sheet.json").read_text())["morph"]["bicep"] == 0.1
    assert "| pick |" in (tmp_path / "sheet.md").read_text()
    assert (tmp_path / "renders.png").stat().st_size > 1000


def test_random_is_refused():
    """inspect needs one design."""
    with pytest.raises(ValueError, match="needs one design"):
        InspectConfig(morph="random")


def test_reachability_tells_short_arms_apart():
    """The human design reaches every sampled workspace point; the shortest links miss some."""
    assert reachability(Morphology.human(), 20, 0) == 1.0
    assert reachability(Morphology.minimum(), 20, 0) < 0.9
