"""magic run: the stages chained, and a rerun that skips finished work."""

import dataclasses
import json
import os
from pathlib import Path

import h5py
import numpy as np
import pytest

from optimize.run import PRESETS, RunConfig, RunError, _split_config, run

TINY = {
    "tasks": ("reach",),
    "episodes": 2,
    "perturb_frames": 2,
    "image_size": 24,
    "workers": 1,
    "train_steps": 3,
    "batch_size": 8,
    "budget": 2,
    "parallel": 1,
    "search_episodes": 1,
    "top_k": 1,
    "top_k_episodes": 1,
    "device": "cpu",
}


#: Numbers of the TINY run, kept across refactors (issue 16: same seeds, same datasets, policies
#: and study values). ``MORPHGYM_WRITE_PIN=1 pytest tests/optimize/test_run.py`` rewrites it after a
#: change that means to alter them; say why in the commit.
PIN = Path(__file__).with_name("pinned_tiny_run.json")


def pinned_numbers(out: Path) -> dict:
    """What a TINY run produced: data, policy and study, as plain numbers."""
    numbers: dict = {}
    for folder in ("reach", "reach-perturbed"):
        frames, sums = 0, np.zeros(8)
        for path in sorted((out / "data" / folder).glob("shard-*.hdf5")):
            with h5py.File(path, "r") as f:
                for name in sorted(f["data"]):
                    actions = f["data"][name]["actions"][:]
                    frames += len(actions)
                    sums += np.abs(actions).sum(axis=0)
        numbers[folder] = {"frames": frames, "abs_action_sums": sums.round(6).tolist()}
    last = (out / "policy" / "metrics.jsonl").read_text().splitlines()[-1]
    numbers["train"] = {k: v for k, v in json.loads(last).items() if k in ("step", "loss")}
    best = json.loads((out / "search" / "best.json").read_text())
    numbers["search"] = {
        "env_steps": best["env_steps"],
        "human": best["human"]["value"],
        # depends on the episode seeds and every action of the closed loop
        "human_final_distance": best["human"]["diagnostics"]["reach"]["final"]["goal_distance"],
        "best_trial": best["best"]["trial"],
        "best_value": best["best"]["value"],
        "best_morph": best["best"]["morph"],
    }
    return numbers


def assert_pinned(numbers: dict) -> None:
    if os.environ.get("MORPHGYM_WRITE_PIN"):
        PIN.write_text(json.dumps(numbers, indent=1) + "\n")
    pinned = json.loads(PIN.read_text())
    assert numbers.keys() == pinned.keys()
    for folder in ("reach", "reach-perturbed"):
        assert numbers[folder]["frames"] == pinned[folder]["frames"], folder
        np.testing.assert_allclose(
            numbers[folder]["abs_action_sums"], pinned[folder]["abs_action_sums"], rtol=1e-4
        )
    # float32 training on another CPU may differ in the last bits; the numbers stay this close
    assert numbers["train"]["step"] == pinned["train"]["step"]
    assert numbers["train"]["loss"] == pytest.approx(pinned["train"]["loss"], rel=1e-3)
    search, want = numbers["search"], pinned["search"]
    assert (search["best_trial"], search["human"]) == (want["best_trial"], want["human"])
    assert search["best_value"] == want["best_value"]
    assert search["env_steps"] == pytest.approx(want["env_steps"], rel=0.02)
    # 200 closed-loop steps amplify another CPU's last bits; other seeds move it by far more
    assert search["human_final_distance"] == pytest.approx(want["human_final_distance"], rel=0.05)
    for joint, delta in want["best_morph"].items():
        assert search["best_morph"][joint] == pytest.approx(delta, abs=1e-6), joint


@pytest.mark.slow
def test_pipeline_runs_and_resumes(tmp_path, capsys):
    """All stages produce their outputs; a second run skips each stage and says so."""
    cfg = RunConfig(out=tmp_path, **TINY)
    log = run(cfg)
    assert {"collect/reach", "perturb/reach", "train", "search"} <= set(log)
    assert log["perturb/reach"]["frames"] == 2 * 2
    assert (tmp_path / "policy" / "checkpoint.pt").exists()
    trained = json.loads((tmp_path / "policy" / "config.json").read_text())
    assert trained["rotation_action"] == "target"  # the quick preset's, beyond the paper
    best = json.loads((tmp_path / "search" / "best.json").read_text())
    assert best["complete"] == 2 and best["human"]["trial"] == 0
    assert_pinned(pinned_numbers(tmp_path))
    capsys.readouterr()
    run(cfg)
    out = capsys.readouterr().out
    assert out.count("skipping") == 4, out  # collect, perturb, train, search
    # the rerun kept the first run's stage times in run.json
    saved = json.loads((tmp_path / "run.json").read_text())
    assert saved["train"] == log["train"] and saved["search"] == log["search"]
    assert saved["total_wall_s"] >= log["train"]["wall_s"] + log["search"]["wall_s"] - 0.1
    # a finished policy of another configuration is an error that names the field, not reused
    with pytest.raises(RunError, match=r"rotation_action: saved 'target', given 'delta'.*delete"):
        run(RunConfig(out=tmp_path, **(TINY | {"rotation_action": "delta"})))


def test_presets_and_config_files(tmp_path):
    """quick is the default; paper is the paper's scale, paper-faithful that with the paper's PRISM;
    a JSON file overrides fields."""
    assert _split_config([])[0] == PRESETS["quick"]
    paper, rest = _split_config(["--config", "paper", "--budget", "5"])
    assert paper.budget == 1000 and paper.parallel == 50 and paper.image_size == 150
    for name in ("quick", "small", "paper"):  # the project's PRISM, beyond the paper
        assert PRESETS[name].rotation_action == "target" and PRESETS[name].perturb_frames == 32
    faithful, _ = _split_config(["--config", "paper-faithful"])  # the paper's PRISM, its scale
    assert (faithful.rotation_action, faithful.perturb_frames) == ("delta", 0)
    assert (
        dataclasses.replace(faithful, out=paper.out, rotation_action="target", perturb_frames=32)
        == paper
    )
    assert rest == ["--budget", "5"]
    path = tmp_path / "cfg.json"
    path.write_text(json.dumps({"budget": 7, "tasks": ["pick"]}))
    cfg, _ = _split_config([f"--config={path}"])
    assert cfg.budget == 7 and cfg.tasks == ("pick",)
    path.write_text(json.dumps({"budgett": 7}))
    with pytest.raises(RunError, match="unknown fields"):
        _split_config(["--config", str(path)])
    with pytest.raises(ValueError, match="non-empty subset"):
        RunConfig(tasks=("fly",))
