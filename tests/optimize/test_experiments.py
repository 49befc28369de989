"""The experiment machinery of ``optimize.experiments`` and the four scripts under ``examples/``."""

import dataclasses
import itertools
import json
import math
import os
import subprocess
import sys
from pathlib import Path
from typing import get_args

import pytest

from morphgym import Morphology
from optimize import experiments as X

ROOT = Path(__file__).resolve().parents[2]


def test_spearman_is_rank_based():
    """Monotone maps keep ρ = ±1; ties take their average rank; a constant side gives nan."""
    assert X.spearman([1, 2, 3, 4], [10, 20, 30, 1000]) == pytest.approx(1.0)
    assert X.spearman([1, 2, 3, 4], [0.9, 0.5, 0.2, 0.1]) == pytest.approx(-1.0)
    # Ties: x ranks (0, 1, 2.5, 2.5), y ranks (0, 1, 2, 3): Pearson of the ranks.
    assert X.spearman([0.1, 0.2, 0.5, 0.5], [1, 2, 3, 4]) == pytest.approx(0.9486832980505138)
    assert math.isnan(X.spearman([0.0, 0.0, 0.0], [1, 2, 3]))
    with pytest.raises(ValueError, match="same length >= 2, got 2, 3"):
        X.spearman([1, 2], [1, 2, 3])


def test_data_for_interpolates_in_log_size():
    """The data a curve needs for a success rate, between two measured sizes in log space."""
    sizes, rates = [10, 100, 1000], [0.1, 0.3, 0.7]
    assert X.data_for(sizes, rates, 0.05) == 10.0
    assert X.data_for(sizes, rates, 0.0) is None  # nothing to match
    assert X.data_for(sizes, rates, 0.3) == pytest.approx(100.0)
    assert X.data_for(sizes, rates, 0.5) == pytest.approx(math.sqrt(100 * 1000))
    assert X.data_for(sizes, rates, 0.9) is None


def test_every_scale_is_consistent():
    """The data sizes grow, the targeted policies' largest size is a real collection, and the
    paper scale carries the paper's numbers."""
    for scale in X.SCALES.values():
        assert list(scale.data_sizes) == sorted(set(scale.data_sizes)), scale.name
        assert scale.base.search.top_k <= scale.base.search.budget
    paper = X.SCALES["paper"].base
    assert (paper.collect.image_size, paper.search.budget, paper.search.episodes) == (
        150,
        1000,
        500,
    )


def test_scales_grow_from_tiny_to_the_paper():
    """Every size of a scale is at least the one below it: tiny ≤ small ≤ medium ≤ paper."""
    order = ["tiny", "small", "medium", "paper"]
    assert sorted(X.SCALES) == sorted(order)

    def sizes(scale: X.Scale) -> list[int]:
        base = scale.base
        return [
            base.collect.episodes,
            base.train.steps,
            base.search.budget,
            base.search.episodes,
            scale.eval_episodes,
            max(scale.data_sizes),
            scale.target_steps,
            scale.multitask_episodes,
            scale.multitask_steps,
            scale.multitask_budget,
            scale.multitask_search_episodes,
        ]

    for lower, upper in itertools.pairwise(order):
        small, large = sizes(X.SCALES[lower]), sizes(X.SCALES[upper])
        assert all(a <= b for a, b in zip(small, large, strict=True)), (lower, upper, small, large)


#: The base runs' numbers as each scale wrote them before they came from magic run's presets:
#: episodes, training steps, batch, image side, encoder, workers (= designs at once), budget,
#: search episodes, top k and its episodes.
BASE_NUMBERS = {
    "tiny": (16, 30, 16, 32, "small", 2, 3, 2, 1, 4),
    "small": (5000, 30000, 64, 64, "small", 2, 20, 24, 3, 64),
    "medium": (10_000, 60_000, 64, 64, "small", 2, 40, 32, 3, 128),
    "paper": (125_000, 500_000, 256, 150, "wide", 50, 1000, 500, 10, 500),
}


@pytest.mark.parametrize("name", sorted(BASE_NUMBERS))
def test_base_run_is_the_preset_on_reach(name):
    """A scale's base run is magic run's preset of its name on reach, searched on reach, with the
    numbers the scale had of its own before."""
    from optimize.run_config import PRESETS

    base = X.SCALES[name].base
    collect, train, search = base.collect, base.train, base.search
    assert (collect.tasks, search.task, search.parallel) == (("reach",), "reach", collect.workers)
    assert (
        collect.episodes,
        train.steps,
        train.batch_size,
        collect.image_size,
        train.image_encoder,
        collect.workers,
        search.budget,
        search.episodes,
        search.top_k,
        search.top_k_episodes,
    ) == BASE_NUMBERS[name]
    assert base.train == PRESETS[name].train


def test_the_papers_prism_is_one_flag_away(tmp_path):
    """``--prism paper`` trains the paper's PRISM in run folders of its own; the default trains the
    project's (target rotation, perturbed reach frames)."""
    tiny = X.parse_args(None, ["--scale", "tiny", "--runs", str(tmp_path)])
    assert tiny == dataclasses.replace(X.SCALES["tiny"], runs=tmp_path) and tiny.prism == "project"
    cfg = tiny.base
    assert cfg.out == tmp_path / "tiny" / "base"
    assert (cfg.train.rotation_action, cfg.collect.perturb_frames) == ("target", 32)
    assert tiny.root == tmp_path / "tiny"
    paper = X.parse_args(None, ["--scale", "tiny", "--prism", "paper"])
    cfg = paper.base.updated(train={"steps": 7})
    assert (cfg.train.rotation_action, cfg.collect.perturb_frames, cfg.train.steps) == (
        "delta",
        0,
        7,
    )
    assert paper.root == Path("runs/experiments/tiny-paper-prism")
    assert paper.results == Path("docs/results")


def test_the_command_line_names_every_scale_and_refuses_others(capsys):
    """``--scale`` offers exactly the keys of SCALES; an unknown value exits with tyro's usage
    error naming it."""
    assert set(get_args(X.ScaleName)) == set(X.SCALES)
    with pytest.raises(SystemExit) as exit_info:
        X.parse_args(None, ["--scale", "huge"])
    assert exit_info.value.code == 2
    assert "huge" in capsys.readouterr().err


@pytest.mark.slow
def test_experiment_scripts_write_their_results(tmp_path):
    """Each example script at the tiny scale writes its table, numbers and figure, and a second
    experiment reuses the first one's base run instead of redoing it."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    args = ["--scale", "tiny", "--runs", str(tmp_path / "runs"), "--results", str(tmp_path / "out")]
    logs = {}
    for name in ("c_privileged_objective", "a_surrogate_fidelity"):
        script = next((ROOT / "examples").glob(f"exp_{name}.py"))
        proc = subprocess.run(
            [sys.executable, str(script), *args],
            env=env,
            capture_output=True,
            text=True,
            timeout=900,
        )
        assert proc.returncode == 0, proc.stderr[-3000:]
        logs[name] = proc.stdout
        result = json.loads((tmp_path / "out" / f"{name}.json").read_text())
        assert result["scale"]["name"] == "tiny"
        assert (tmp_path / "out" / f"{name}.png").stat().st_size > 10_000
        assert (tmp_path / "out" / f"{name}.md").read_text().startswith("| design |")
        for row in result["rows"]:
            rates = [v for k, v in row.items() if k.startswith("π") and isinstance(v, float)]
            assert rates and all(0.0 <= v <= 1.0 for v in rates), row
            # each rate is k of the scale's held-out episodes (4 at tiny), not some other count
            n = result["scale"]["eval_episodes"]
            assert all(abs(v * n - round(v * n)) < 1e-9 for v in rates), (n, row)
    c = json.loads((tmp_path / "out" / "c_privileged_objective.json").read_text())
    assert [r["design"] for r in c["rows"]] == ["π_R-optimised", "π_P-optimised", "human"]
    # the reach goal's occlusion rate is the one measured for that design: its quality sheet's
    # (kept in the run folder), 1 - the mean visible fraction of the goal over its expert frames
    for r in c["rows"]:
        key = X.design_key(Morphology.from_any(r["morph"]))
        sheet = json.loads(
            (tmp_path / "runs" / "tiny" / "inspect" / key / "sheet.json").read_text()
        )
        assert r["goal occluded"] == sheet["tasks"]["reach"]["occlusion_rate"], (key, r)
        assert 0.0 <= r["goal occluded"] < 1.0  # the goal is seen in some frame of every design
    a = json.loads((tmp_path / "out" / "a_surrogate_fidelity.json").read_text())
    assert [r["design"] for r in a["rows"]] == ["human", "best", "random 0"]
    # the second script found the base run of the first one on disk
    assert "already in" in logs["a_surrogate_fidelity"]
    assert "skipping" in logs["a_surrogate_fidelity"]

    # Evaluations are kept beside the policy: C's score of the human design is A's, read back; a
    # changed checkpoint is evaluated afresh.
    scale, policy, human = (
        X.parse_args(None, args),
        tmp_path / "runs/tiny/base/policy",
        Morphology.human(),
    )
    cached = policy / "evals" / f"human_reach_onboard_{scale.eval_episodes}_{X.HELD_OUT_SEED}.json"
    saved = json.loads(cached.read_text())
    assert saved["result"]["success"] == c["rows"][2]["π_R success"] == a["rows"][0]["π_R"]
    saved["result"]["success"] = 0.123  # a value no 4-episode evaluation gives
    cached.write_text(json.dumps(saved))
    assert X.success(scale, policy, human)["success"] == 0.123
    checkpoint = policy / "checkpoint.pt"
    os.utime(checkpoint, ns=(checkpoint.stat().st_atime_ns, checkpoint.stat().st_mtime_ns + 10**9))
    assert X.success(scale, policy, human)["success"] == c["rows"][2]["π_R success"]
