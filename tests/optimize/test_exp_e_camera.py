"""Experiment E (``examples/exp_e_camera.py``): its runs, its keys for camera designs, and a tiny run
end to end (two policies, four searches, held-out scores, md/json/png)."""

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from morphgym import Morphology
from optimize import experiments as X
from optimize.app.config import RunError
from optimize.app.presets import PRESETS
from optimize.design_space import check_policy_design
from optimize.errors import SearchError

ROOT = Path(__file__).resolve().parents[2]
MOVED = Morphology.from_any({"camera_pitch": 0.1, "camera_height": -0.02})


def _script():
    path = ROOT / "examples" / "exp_e_camera.py"
    spec = importlib.util.spec_from_file_location("exp_e_camera", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["exp_e_camera"] = module
    spec.loader.exec_module(module)
    return module


def test_the_two_arms_differ_in_the_mount_alone(tmp_path):
    e = _script()
    scale = X.parse_args(None, ["--scale", "small", "--runs", str(tmp_path)])
    arms = e.arms(scale)
    mounts, fixed = arms["mounts"], arms["fixed"]
    assert mounts.collect.camera_design and not fixed.collect.camera_design
    assert mounts.collect.episodes == fixed.collect.episodes == 5000  # the small preset's
    assert mounts.train.steps == fixed.train.steps == e.STEPS["small"]
    assert mounts.train == fixed.train and mounts.search == fixed.search
    assert mounts.out == tmp_path / "small" / "e_camera" / "mounts"
    tiny = e.arms(X.parse_args(None, ["--scale", "tiny", "--runs", str(tmp_path)]))
    assert tiny["mounts"].train.steps == PRESETS["tiny"].train.steps  # no E steps: the preset's


def test_a_moved_camera_has_a_key_and_a_line_of_its_own():
    human = Morphology.human()
    assert X.design_key(human) == "human" and X.fmt_camera(human) == "today's"
    assert X.design_key(MOVED) == "human_cam_fo+0_he-20_pi+100"  # never the human's cache
    assert X.fmt_camera(MOVED) == "height -2.0 cm, pitch +5.7 °"
    links = Morphology.from_any({"bicep": 0.05})
    moved = Morphology.from_any({"bicep": 0.05, "camera_forward": 0.01})
    assert X.design_key(moved).startswith(X.design_key(links) + "_cam_fo+10")


def test_a_camera_search_needs_a_policy_that_learned_the_mount():
    with pytest.raises(
        RunError, match=r"search\.design=camera moves the camera.*--collect\.camera-design"
    ):
        PRESETS["tiny"].updated(search={"design": "camera"})
    ok = PRESETS["tiny"].updated(collect={"camera_design": True}, search={"design": "both"})
    assert ok.search.design == "both"
    check_policy_design(None, "both")  # an expert search: nothing to check


@pytest.mark.slow
def test_experiment_e_writes_its_results(tmp_path):
    """`exp_e_camera.py --scale tiny --train-seeds 1`: both arms collected and trained, four
    searches, every best design scored by the policies that can drive it, and a rerun that reads
    everything back; the fixed policy is refused a camera search before any trial."""
    args = ["--scale", "tiny", "--runs", str(tmp_path / "runs"), "--results", str(tmp_path / "out")]
    command = [
        sys.executable,
        str(ROOT / "examples" / "exp_e_camera.py"),
        *args,
        "--train-seeds",
        "1",
    ]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.run(command, env=env, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    result = json.loads((tmp_path / "out" / "e_camera.json").read_text())
    names = ["human", "mounts: links", "mounts: camera", "mounts: both", "fixed: links"]
    assert [r["design"] for r in result["rows"]] == names
    assert set(result["searches"]) == set(names[1:])
    for name, history in result["searches"].items():
        assert history["designs"] == 3, name
    top = {name: Morphology.from_any(k[0]["morph"]) for name, k in result["top_k"].items()}
    assert top["mounts: links"].default_camera and top["fixed: links"].default_camera
    assert top["mounts: camera"].to_dict() == Morphology.human().to_dict()  # the human links
    for row in result["rows"]:
        design = Morphology.from_any(row["morph"])
        assert 0.0 <= row["mounts success"] <= 1.0
        # the fixed policy scores only designs on today's mount
        assert (row["fixed success"] is None) == (not design.default_camera), row
        assert 0.0 <= row["goal occluded"] <= 1.0
    md = (tmp_path / "out" / "e_camera.md").read_text()
    assert md.startswith("| design | links [cm] | camera |") and "Co-design against links" in md
    for png in ("e_camera.png", "e_camera_searches.png"):
        assert (tmp_path / "out" / png).stat().st_size > 10_000
    walls = result["walls_s"]
    stages = {"mounts/collect/reach", "mounts/policy", "mounts/search_both"}
    stages |= {"fixed/perturb/reach (worker-s)"}
    assert stages <= set(walls) and all(walls[s] > 0 for s in stages)

    rerun = subprocess.run(command, env=env, capture_output=True, text=True, timeout=900)
    assert rerun.returncode == 0, rerun.stderr[-3000:]
    assert rerun.stdout.count("already trained") == 2  # each arm's policy
    assert rerun.stdout.count("already done, skipping") == 4
    again = json.loads((tmp_path / "out" / "e_camera.json").read_text())
    assert again["rows"] == result["rows"] and set(again["walls_s"]) == set(walls)

    fixed = tmp_path / "runs" / "tiny" / "e_camera" / "fixed" / "policy"
    with pytest.raises(SearchError, match=r"trained on today's mount alone.*--design links"):
        check_policy_design(fixed, "camera")
    check_policy_design(fixed.parent.parent / "mounts" / "policy", "both")
