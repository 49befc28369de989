"""magic plan: each stage's work from the real configs, times from the measured rates."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from optimize.app import cli
from optimize.app.plan import GPU_RATES, RATES, StagePlan, _at_size, main, plan
from optimize.app.presets import PRESETS
from optimize.search import TASK_GROUPS
from prism.data import memory_needed


def _row(rows: list[StagePlan], stage: str) -> StagePlan:
    return next(r for r in rows if r.stage == stage)


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_collect_episodes_are_the_presets(name: str) -> None:
    """One collect row per task of the preset, with its collect config's episodes."""
    cfg = PRESETS[name]
    rows = plan(cfg)
    collected = {r.stage: r.counts["episodes"] for r in rows if r.stage.startswith("collect/")}
    assert collected == {f"collect/{t}": cfg.collect_config(t).episodes for t in cfg.tasks}


def test_perturbed_frames_and_training_samples_are_exact() -> None:
    """Paper: 32 frames per demonstration of every task, 500,000 × 256 training samples."""
    rows = plan(PRESETS["paper"])
    for task in ("reach", "pick", "place", "close"):
        assert _row(rows, f"perturb/{task}").counts["frames"] == 125_000 * 32
    assert _row(rows, "train").counts["samples"] == 500_000 * 256


def test_paper_faithful_perturbs_nothing() -> None:
    """The paper's PRISM (--perturb.frames 0) has no perturb stage."""
    assert not [r for r in plan(PRESETS["paper-faithful"]) if r.stage.startswith("perturb/")]


def test_search_counts_designs_times_episodes() -> None:
    """Paper: (1000 designs × 200 + top 10 × 500) episodes on each of the 4 tasks."""
    cfg = PRESETS["paper"]
    search = _row(plan(cfg), "search")
    assert len(TASK_GROUPS[cfg.search.task]) == 4
    assert search.counts["designs"] == 1000
    assert search.counts["episodes"] == (1000 * 200 + 10 * 500) * 4


def test_bytes_scale_with_image_size() -> None:
    """150² images hold (150/64)² the raw bytes of 64² ones, and take more disk."""
    small = plan(PRESETS["quick"])
    large = plan(PRESETS["quick"].updated(collect={"image_size": 150}))
    for stage in ("collect/reach", "perturb/reach"):
        a, b = _row(small, stage), _row(large, stage)
        assert b.counts["raw_image_bytes"] * 64**2 == a.counts["raw_image_bytes"] * 150**2
        assert b.disk_bytes is not None and a.disk_bytes is not None
        assert b.disk_bytes > 2 * a.disk_bytes


def test_memory_is_prisms_estimate() -> None:
    """The train row's memory is prism.data.memory_needed of the dataset's samples."""
    train = _row(plan(PRESETS["paper"]), "train")
    assert train.counts["memory_bytes"] == memory_needed(train.counts["dataset_samples"])


def test_rates_interpolate_in_pixels() -> None:
    """At a measured size the measured rate; between, the time per unit linear in pixels."""
    assert _at_size("eval", 64, per_unit=True) == pytest.approx(RATES["eval/64"].value)
    t64, t150 = 1 / RATES["eval/64"].value, 1 / RATES["eval/150"].value
    expected = 1 / (t64 + (t150 - t64) * (100**2 - 64**2) / (150**2 - 64**2))
    assert _at_size("eval", 100, per_unit=True) == pytest.approx(expected)
    assert _at_size("train/keypoint", 64, per_unit=True) is None


def test_every_rate_is_dated_and_sourced() -> None:
    """Each measured figure carries a date and the run it came from."""
    for key, rate in {**RATES, **GPU_RATES}.items():
        assert re.fullmatch(r"\d{4}-\d{2}-\d{2}", rate.date), key
        assert rate.value > 0 and rate.source, key


def test_gpu_column_says_not_measured() -> None:
    """Until GPU figures exist the train row's GPU column says 'not measured'."""
    assert not GPU_RATES
    assert _row(plan(PRESETS["paper"]), "train").gpu == "not measured"


def test_unmeasured_encoder_has_no_time(capsys: pytest.CaptureFixture[str]) -> None:
    """The keypoint encoder was not measured: its training time says so, the rest is timed."""
    assert main(["--config", "tiny", "--train.model.image-encoder", "keypoint"]) == 0
    out = capsys.readouterr().out
    assert re.search(r"^train\s+not measured", out, re.MULTILINE)
    assert "stages not measured left out" in out


def test_unknown_config_is_a_clear_error(capsys: pytest.CaptureFixture[str]) -> None:
    """An unknown --config exits 2 naming it and the presets."""
    assert main(["--config", "huge"]) == 2
    err = capsys.readouterr().err
    assert "'huge'" in err and "paper" in err and "quick" in err


def test_json_config_like_magic_run(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A JSON config file is read over the quick preset, as magic run reads it."""
    path = tmp_path / "run.json"
    path.write_text(json.dumps({"collect": {"episodes": 123}, "search": {"budget": 7}}))
    assert main(["--config", str(path)]) == 0
    out = capsys.readouterr().out
    assert "123 episodes" in out and "7 designs" in out


def test_magic_plan_is_a_command(capsys: pytest.CaptureFixture[str]) -> None:
    """`magic plan --config paper` prints every stage."""
    assert cli.main(["plan", "--config", "paper"]) == 0
    out = capsys.readouterr().out
    for stage in ("collect/place", "perturb/close", "train", "search", "report", "total"):
        assert re.search(rf"^{stage}\s", out, re.MULTILINE), stage
