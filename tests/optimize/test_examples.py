"""The notebook-style example runs top to bottom, as a script, at its own (tiny) sizes."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


@pytest.mark.slow
def test_train_in_notebook_runs(tmp_path):
    """Every cell: collection, training, acting with both branches, scoring two designs."""
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    done = subprocess.run(
        [sys.executable, str(EXAMPLES / "train_in_notebook.py")],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    out = done.stdout
    assert "40 episodes," in out, out
    assert "onboard action" in out and "privileged action" in out, out
    assert out.count("success ") == 2, out
    assert (tmp_path / "runs/notebook/policy/checkpoint.pt").exists()
    assert (tmp_path / "runs/notebook/data").is_dir()
