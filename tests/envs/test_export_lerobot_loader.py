"""lerobot's own loader on the LeRobot export: lerobot 0.4.4's `LeRobotDataset` reads it in the side
environment `.venv-lerobot` (built by `make check-lerobot`), every frame and action equal to the
HDF5 source, and a few ACT training steps run on it; a camera-design export's (10,) morphology
loads with its names.

lerobot is not installed beside morphgym (0.4.x pins torch below this project's, every later
lerobot needs Python >= 3.12), so lerobot runs in a subprocess with the side environment's Python,
on `lerobot_side_check.py` beside this file; what the source holds goes to it as an .npz. Without
`.venv-lerobot` (CI, a fresh checkout) the test is skipped: that environment is a few GB.
"""

import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

from morphgym.collect import CollectConfig, collect
from morphgym.dataset import episode_groups, read_observations
from morphgym.export.lerobot import export_lerobot
from morphgym.morphology import DESIGN_VARIABLES
from morphgym.schema import PRIVILEGED_KEYS

ROOT = Path(__file__).resolve().parents[2]
SIDE_PYTHON = ROOT / ".venv-lerobot" / "bin" / "python"
SCRIPT = Path(__file__).with_name("lerobot_side_check.py")
SIZE = 24  # tiny images keep collection and ACT's ResNet fast
TASK = "reach the goal pose"  # the reach task's instruction, the string lerobot must hand back
#: Run with the side environment's Python: `observation.morphology` as LeRobotDataset hands it,
#: every frame, against the source's (EXPORT_DIR EXPECTED_NPZ); one JSON line.
MORPHOLOGY_CHECK = """
import json, sys
import numpy as np
from lerobot.datasets.lerobot_dataset import LeRobotDataset
dataset = LeRobotDataset("local/x", root=sys.argv[1])
got = np.stack([dataset[i]["observation.morphology"].numpy() for i in range(len(dataset))])
print(json.dumps({
    "names": dataset.meta.features["observation.morphology"]["names"],
    "shape": list(got.shape),
    "equal": bool(np.array_equal(got, np.load(sys.argv[2])["morph"])),
}))
"""

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(
        not SIDE_PYTHON.is_file(),
        reason=f"no lerobot side environment ({SIDE_PYTHON.relative_to(ROOT)}): "
        "`make check-lerobot` builds it (lerobot 0.4.4, torch 2.14.1; a few GB) and runs this test",
    ),
]


def source_arrays(data: Path) -> dict[str, np.ndarray]:
    """What the HDF5 shards hold, frame by frame in dataset order, as the export should carry it:
    images, actions (the label), the state vectors, and each episode's end frame (exclusive)."""
    images, actions, state, environment, ends = [], [], [], [], []
    for group in episode_groups(data):
        obs = read_observations(group)
        images.append(obs["image"])
        actions.append(group["actions"][()])
        state.append(np.concatenate([obs["goal"], obs["task"]], axis=1))
        environment.append(np.concatenate([obs["privileged"][k] for k in PRIVILEGED_KEYS], axis=1))
        ends.append(sum(len(a) for a in actions))
    return {
        "images": np.concatenate(images),
        "actions": np.concatenate(actions),
        "state": np.concatenate(state),
        "environment_state": np.concatenate(environment),
        "episode_ends": np.array(ends),
    }


def side_run(args: list[str], tmp_path: Path) -> dict:
    """Runs the side environment's Python on ``args``; returns the JSON of its last line.

    The side environment alone: no PYTHONPATH into this checkout, the Hub offline (a failed local
    load must not turn into a download), Hugging Face's caches and wandb kept in tmp_path."""
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env.update(
        HF_HUB_OFFLINE="1",
        HF_HOME=str(tmp_path / "hf"),
        HF_LEROBOT_HOME=str(tmp_path / "hf" / "lerobot"),
        WANDB_MODE="disabled",
    )
    result = subprocess.run(
        [str(SIDE_PYTHON), *args],
        capture_output=True,
        text=True,
        env=env,
        cwd=tmp_path,
        timeout=300,
    )
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-5000:]
    return json.loads(result.stdout.strip().splitlines()[-1])


def test_lerobot_loads_the_export_and_trains_act(tmp_path):
    """lerobot 0.4.4 loads a 2-episode PNG export with the action's delta_timestamps: every image
    (uint8 after lerobot's float conversion), action, action chunk with its padding flags and state
    vector equals the source exactly, the task comes back as its string; 3 ACT steps give finite
    losses."""
    data = tmp_path / "data"
    cfg = CollectConfig(
        task="reach", episodes=2, morph="random", out=data, image_size=SIZE, unit_size=2
    )
    assert collect(cfg)["episodes"] == 2
    out = export_lerobot(data, tmp_path / "lerobot" / "reach")  # PNG frames: lossless
    expected = source_arrays(data)
    np.savez(tmp_path / "expected.npz", **expected)
    report = side_run([str(SCRIPT), str(out), str(tmp_path / "expected.npz")], tmp_path)

    assert (report["lerobot"], report["torch"].split("+")[0]) == ("0.4.4", "2.14.1")
    assert not report["morphgym_imported"]
    frames = len(expected["actions"])
    assert (report["frames"], report["episodes"], report["fps"]) == (frames, 2, 20)
    assert report["delta_timestamps"] == {"action": [i / 20 for i in range(10)]}
    assert report["mismatches"] == {
        "image": 0,
        "action": 0,
        "action_chunk": 0,
        "action_is_pad": 0,
        "state": 0,
    }
    assert report["tasks"] == [repr(TASK)]  # repr: the string itself, not a number or an array
    assert report["image_features"] == ["observation.images.onboard"]
    assert len(report["losses"]) == 3 and all(np.isfinite(report["losses"]))


def test_lerobot_loads_a_camera_design_export(tmp_path):
    """lerobot 0.4.4 loads the export of a --camera-design dataset: observation.morphology is
    (10,) per frame, named by the design variables, equal to the source's obs/morph."""
    data = tmp_path / "data"
    cfg = CollectConfig(
        task="reach", episodes=2, unit_size=2, image_size=SIZE, out=data, camera_design=True
    )
    assert collect(cfg)["episodes"] == 2
    out = export_lerobot(data, tmp_path / "lerobot" / "cameras")
    morph = np.concatenate([read_observations(g)["morph"] for g in episode_groups(data)])
    np.savez(tmp_path / "expected.npz", morph=morph)
    report = side_run(["-c", MORPHOLOGY_CHECK, str(out), str(tmp_path / "expected.npz")], tmp_path)
    assert report == {"names": list(DESIGN_VARIABLES), "shape": [len(morph), 10], "equal": True}
