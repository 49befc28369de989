"""The search report (plots, renders, videos from a study) and the evaluator's Ray backend."""

import dataclasses
import json

import imageio.v2 as imageio
import numpy as np
import optuna
import pytest

from morphgym import Morphology
from optimize.evaluate import EvalConfig, evaluate
from optimize.report import ReportConfig, ReportError, write_report
from optimize.search import SearchConfig, search, study_storage

TARGET = np.array([0.1, 0.2, 0.3, 0.0, -0.1, 0.1, 0.05])


def synthetic(morph: Morphology) -> float:
    """A cheap objective with its optimum at TARGET."""
    return -float(np.sum((morph.to_array() - TARGET) ** 2))


@pytest.fixture(scope="module")
def tiny_study(tmp_path_factory):
    """The issue's tiny study: 3 reach designs scored by the expert on 2 episodes each."""
    out = tmp_path_factory.mktemp("search")
    cfg = SearchConfig(
        objective="expert",
        task="reach",
        budget=3,
        episodes=2,
        eval=EvalConfig(image_size=24),
        top_k=1,
        top_k_episodes=2,
        out=out,
    )
    return out, search(cfg)


def test_report_from_tiny_study(tiny_study, tmp_path):
    """The page names the best and the human design; plots, renders and videos are non-trivial."""
    search_dir, summary = tiny_study
    page = write_report(ReportConfig(search_dir=search_dir, out=tmp_path))
    text = page.read_text()
    best = summary["best"]["trial"]
    assert f"| human | {summary['human']['trial']} |" in text and f"| best | {best} |" in text
    # The expert reaches on seeds 0 and 1 with every design here: 2/2 and its Wilson interval.
    assert "| human | 0 | 1.00 [0.34, 1.00] |" in text
    assert (
        "Parameter importances not computed" in text and not (tmp_path / "importances.png").exists()
    )
    for name in ("history", "lengths", "designs"):
        image = imageio.imread(tmp_path / f"{name}.png")
        assert image.std() > 0, name
    assert imageio.imread(tmp_path / "designs.png").shape[:2] == (480, 2 * 1120 + 16)
    for name in ("human", "best"):
        video = tmp_path / f"{name}.mp4"
        assert video.stat().st_size > 1000 and f"[{name}.mp4]({name}.mp4)" in text
        frame = imageio.mimread(video, memtest=False)[0]
        assert frame.shape == (480, 1120, 3) and frame.std() > 0
    numbers = json.loads((tmp_path / "report.json").read_text())
    assert numbers["designs"][0]["per_task"]["reach"]["episodes"] == 2  # reused, not re-run
    # Why episodes fail, from the search's own evaluations: the expert ends within 3 cm.
    row = next(r for r in text.splitlines() if r.startswith("| human | reach | goal_angle"))
    assert float(row.split("goal_distance ")[1].split("mm")[0]) < 30


def test_report_reevaluates_on_paired_seeds(tmp_path):
    """Without per-task numbers the report evaluates each design on the asked paired episodes."""
    cfg = SearchConfig(
        objective="expert", budget=12, top_k=2, eval=EvalConfig(image_size=24), out=tmp_path / "s"
    )
    summary = search(cfg, objective=synthetic)
    write_report(
        ReportConfig(search_dir=cfg.out, out=tmp_path / "r", top_k=2, episodes=3, videos=False)
    )
    numbers = json.loads((tmp_path / "r" / "report.json").read_text())
    best = numbers["designs"][1]
    assert best["name"] == "best" and best["trial"] in [r["trial"] for r in summary["top_k"]]
    direct = evaluate(None, best["morph"], "reach", episodes=3, mode="expert", image_size=24)
    assert best["per_task"]["reach"]["successes"] == sum(direct.successes)
    assert best["per_task"]["reach"]["interval"] == list(direct.interval)
    assert (tmp_path / "r" / "importances.png").exists()
    assert not list((tmp_path / "r").glob("*.mp4"))


def test_study_of_before_the_nesting_reports_the_same(tmp_path):
    """A study whose stored config is flat (its evaluation settings at the top, as searches stored
    it before ``SearchConfig.eval``) gets the same report as with the nested config of today."""
    cfg = SearchConfig(
        objective="expert",
        budget=2,
        episodes=1,
        top_k=1,
        top_k_episodes=1,
        eval=EvalConfig(image_size=24, envs_per_worker=2),
        out=tmp_path / "s",
    )
    search(cfg)
    report = ReportConfig(search_dir=cfg.out, out=tmp_path / "nested", episodes=3, videos=False)
    page = write_report(report).read_text()
    assert "at 24 × 24" in page and "| human | 0 | 1.00 [0.44, 1.00] |" in page
    study = optuna.load_study(study_name="magic", storage=study_storage(cfg.out))
    stored = study.user_attrs["config"]
    settings = ("image_size", "workers", "envs_per_worker", "precision", "backend")
    flat = {k: v for k, v in stored.items() if k != "eval"} | {
        k: stored["eval"][k] for k in settings
    }
    study.set_user_attr("config", flat)
    old = write_report(dataclasses.replace(report, out=tmp_path / "flat"))
    assert old.read_text() == page
    numbers = [json.loads((tmp_path / d / "report.json").read_text()) for d in ("nested", "flat")]
    assert [n.pop("config")["out"] for n in numbers] == [
        str(tmp_path / d) for d in ("nested", "flat")
    ]
    assert numbers[0] == numbers[1]  # the search config resolved from either form included
    assert SearchConfig.from_stored(numbers[0]["search_config"], out=cfg.out) == cfg


def test_missing_study_names_what_exists(tiny_study, tmp_path):
    """A folder without a journal, or an unknown study name, is a ReportError that says so."""
    search_dir, _ = tiny_study
    with pytest.raises(ReportError, match="no study journal"):
        write_report(ReportConfig(search_dir=tmp_path, out=tmp_path / "r"))
    with pytest.raises(ReportError, match=r"studies there: \['magic'\]"):
        write_report(ReportConfig(study="nope", search_dir=search_dir, out=tmp_path / "r"))


def test_ray_backend_equals_serial():
    """Ray tasks give the same episodes, outcomes and step counts as one process."""
    ray = pytest.importorskip("ray")
    serial = evaluate(
        None, Morphology(bicep=0.2), "reach", episodes=4, mode="expert", image_size=24
    )
    if ray.is_initialized():  # another test's local Ray, started with other settings
        ray.shutdown()
    ray.init(num_cpus=2, include_dashboard=False)
    try:
        remote = evaluate(
            None,
            Morphology(bicep=0.2),
            "reach",
            episodes=4,
            mode="expert",
            image_size=24,
            workers=2,
            envs_per_worker=1,
            backend="ray",
        )
    finally:
        ray.shutdown()
    assert remote == serial and serial.seeds == (0, 1, 2, 3)


@pytest.mark.slow
def test_report_with_a_policy(tmp_path):
    """A study searched with π_R gets its videos driven by that policy, read from the study."""
    from morphgym.collect import CollectConfig, collect
    from prism import PRISMConfig, PrismDataset, Trainer

    collect(CollectConfig(task="reach", episodes=2, out=tmp_path / "data", image_size=24))
    run = tmp_path / "run"
    train = PRISMConfig(out=run, steps=2, batch_size=8, device="cpu", num_workers=0, progress=False)
    Trainer(train).fit(PrismDataset(tmp_path / "data"))
    cfg = SearchConfig(
        policy=run,
        budget=2,
        episodes=1,
        top_k=1,
        top_k_episodes=1,
        eval=EvalConfig(image_size=24),
        out=tmp_path,
    )
    search(cfg)
    page = write_report(ReportConfig(search_dir=tmp_path, out=tmp_path / "r", video_steps=5))
    text = page.read_text()
    assert "objective: `onboard`" in text and str(run.resolve()) in text
    videos = json.loads((tmp_path / "r" / "report.json").read_text())["videos"]
    assert all(1 <= videos[name]["reach"]["steps"] <= 5 for name in ("human", "best"))
    assert (tmp_path / "r" / "best.mp4").stat().st_size > 1000


def test_missing_policy_is_one_line(tiny_study, tmp_path, capsys):
    """magic report --objective onboard --policy of a missing path exits 2 with one line naming it."""
    from optimize.report import main

    search_dir, _ = tiny_study
    missing = tmp_path / "nope"
    args = ["--search-dir", str(search_dir), "--out", str(tmp_path / "r")]
    assert main([*args, "--objective", "onboard", "--policy", str(missing)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("magic report: ") and str(missing) in err[0]
