"""`magic train` (prism.cli.train_main) and the package's import boundary."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from prism import load_policy
from prism.cli import train_main

FAST = ["--steps", "2", "--batch-size", "4", "--num-workers", "0", "--no-progress"]
SMALL = ["--model.hidden-dim", "16", "--model.embed-dim", "8", "--model.morph-dim", "4"]


def test_train_writes_a_run(dataset_dir: Path, tmp_path: Path) -> None:
    """`magic train --data DIR --out RUN --steps 2` trains and writes the run folder."""
    out = tmp_path / "run"
    assert train_main(["--data", str(dataset_dir), "--out", str(out), *FAST, *SMALL]) == 0
    assert {p.name for p in out.iterdir()} == {
        "config.json",
        "stats.json",
        "checkpoint.pt",
        "metrics.jsonl",
    }
    assert json.loads((out / "config.json").read_text())["model"]["hidden_dim"] == 16
    assert load_policy(out).step == 2


def test_resume_flag_extends_a_run(dataset_dir: Path, tmp_path: Path) -> None:
    """--resume continues to the new --steps; without it the run folder is protected."""
    args = ["--data", str(dataset_dir), "--out", str(tmp_path / "run"), *FAST, *SMALL]
    assert train_main(args) == 0
    assert train_main(args) == 2
    assert train_main([*args, "--steps", "3", "--resume"]) == 0
    assert load_policy(tmp_path / "run").step == 3


def test_errors_are_one_line_and_status_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A missing dataset prints one clear line and returns 2."""
    assert train_main(["--data", str(tmp_path / "none"), "--out", str(tmp_path / "r")]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_bad_choice_is_rejected_by_the_parser(tmp_path: Path) -> None:
    """An unknown --regime exits with the parser's usage error."""
    with pytest.raises(SystemExit) as exit_info:
        train_main(["--data", str(tmp_path), "--regime", "teacher"])
    assert exit_info.value.code == 2


def test_module_help_and_import_boundary() -> None:
    """`python -m prism.cli --help` lists the config options; prism never loads the simulator."""
    root = Path(__file__).resolve().parents[2]
    help_text = subprocess.run(
        [sys.executable, "-m", "prism.cli", "--help"],
        cwd=root,
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    for option in ("--data", "--out", "--steps", "--regime", "--resume", "--model.image-encoder"):
        assert option in help_text
    code = (
        "import sys, prism, prism.cli; "
        "bad = [m for m in ('mujoco', 'mink', 'dm_control', 'morphgym') if m in sys.modules]; "
        "assert not bad, bad"
    )
    subprocess.run([sys.executable, "-c", code], cwd=root, check=True)
