"""The surrogate evaluator and the morphology search."""

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import optuna
import pytest
import tyro

from morphgym import DELTA_RANGES, LINKS, Morphology
from optimize.evaluate import HELD_OUT_SEED, EvalConfig, EvaluationError, evaluate
from optimize.search import SearchConfig, SearchError, open_study, search, study_storage

TARGET = np.array([0.1, 0.2, 0.3, 0.0, -0.1, 0.1, 0.05])


def synthetic(morph: Morphology) -> float:
    """A cheap objective with its optimum at TARGET."""
    return -float(np.sum((morph.to_array() - TARGET) ** 2))


def flaky(morph: Morphology) -> float:
    """Fails for long biceps."""
    if morph.bicep > 0.2:
        raise RuntimeError("simulated crash")
    return morph.torso


def test_search_finds_synthetic_optimum(tmp_path):
    """TPE over the paper's space gets close to the optimum of a synthetic objective."""
    cfg = SearchConfig(objective="expert", budget=60, out=tmp_path, top_k=1)
    summary = search(cfg, objective=synthetic)
    best = np.array([summary["best"]["morph"][k] for k in LINKS])
    assert np.abs(best - TARGET).max() < 0.12, best
    assert summary["best"]["value"] > -0.02


def test_human_first_and_resume(tmp_path):
    """Trial 0 is the human design; a rerun with a larger budget keeps the finished trials."""
    cfg = SearchConfig(objective="expert", budget=4, out=tmp_path, sampler="random")
    search(cfg, objective=synthetic)
    first = [t.params for t in open_study(cfg).trials]
    assert all(v == 0.0 for v in first[0].values())
    search(
        SearchConfig(objective="expert", budget=7, out=tmp_path, sampler="random"),
        objective=synthetic,
    )
    trials = open_study(cfg).trials
    assert len(trials) == 7 and [t.params for t in trials[:4]] == first
    for t in trials:
        for link, (lo, hi) in DELTA_RANGES.items():
            assert lo <= t.params[link] <= hi


def test_failed_trial_is_recorded(tmp_path):
    """A trial whose evaluation raises is stored as FAIL with its error; the study goes on."""
    cfg = SearchConfig(objective="expert", budget=12, out=tmp_path, sampler="random")
    summary = search(cfg, objective=flaky)
    failed = [t for t in open_study(cfg).trials if t.state == optuna.trial.TrialState.FAIL]
    assert failed and summary["failed"] == len(failed)
    assert "simulated crash" in failed[0].user_attrs["error"]


def test_evaluator_is_paired_and_deterministic():
    """Same seeds for every design; serial equals parallel; the interval brackets the rate."""
    a = evaluate(None, None, "reach", episodes=4, mode="expert", image_size=24, envs_per_worker=2)
    b = evaluate(
        None, None, "reach", episodes=4, mode="expert", image_size=24, workers=2, envs_per_worker=1
    )
    c = evaluate(None, Morphology(bicep=0.2), "reach", episodes=4, mode="expert", image_size=24)
    assert a == b and a.seeds == c.seeds == (0, 1, 2, 3)
    # one EvalConfig is the same as its fields given one by one; a field given beside it wins
    config = EvalConfig(mode="expert", episodes=4, image_size=24, envs_per_worker=2, seed=7)
    assert evaluate(None, None, "reach", config=config, seed=0) == a
    lo, hi = a.interval
    assert lo <= a.success_rate <= hi and a.success_rate == 1.0


def test_bad_evaluator_arguments():
    """Bad task, mode, missing policy or search config name what is expected."""
    with pytest.raises(ValueError, match="unknown task"):
        evaluate(None, None, "stack", mode="expert")
    with pytest.raises(ValueError, match="give a policy"):
        evaluate(None, None, "reach", mode="onboard")
    with pytest.raises(ValueError, match="--policy is needed"):
        SearchConfig(objective="onboard")
    with pytest.raises(SearchError, match="reduction_factor must be >= 2, got 1"):
        SearchConfig(objective="expert", reduction_factor=1)
    with pytest.raises(ValueError, match="precision 'float16' is not 'float32' or 'bfloat16'"):
        evaluate("runs/any", None, "reach", precision="float16")  # type: ignore[arg-type]
    with pytest.raises(EvaluationError, match=r"unknown evaluate option\(s\) \['episode'\]"):
        evaluate(None, None, "reach", mode="expert", episode=3)
    with pytest.raises(EvaluationError, match=r"must be >= 1 \(got 0, 1, 8\)"):
        EvalConfig(episodes=0)
    with pytest.raises(EvaluationError, match="backend 'dask' is not"):
        EvalConfig(backend="dask")  # type: ignore[arg-type]
    # the search scores every design as its eval says: its objective, from seed 1e6 + its seed
    scfg = SearchConfig(objective="expert", seed=3, eval=EvalConfig(image_size=24, workers=2))
    assert scfg.eval == EvalConfig(
        mode="expert", episodes=20, seed=HELD_OUT_SEED + 3, workers=2, image_size=24
    )
    assert dataclasses.replace(scfg, seed=5).eval.seed == HELD_OUT_SEED + 5  # derived, not kept


@pytest.mark.slow
def test_killed_study_resumes(tmp_path):
    """SIGKILL mid-study, then the same command: no finished trial lost, budget reached."""
    args = [
        sys.executable,
        "-m",
        "optimize.app.cli",
        "optimize",
        "--objective",
        "expert",
        "--task",
        "reach",
        "--budget",
        "6",
        "--episodes",
        "2",
        "--eval.image-size",
        "24",
        "--top-k",
        "1",
        "--top-k-episodes",
        "2",
        "--out",
        str(tmp_path),
    ]
    proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    cfg = SearchConfig(objective="expert", out=tmp_path)
    deadline = time.time() + 300
    while time.time() < deadline:
        if (tmp_path / "study.journal").exists():
            done = [t for t in open_study(cfg).trials if t.state.is_finished()]
            if len(done) >= 2:
                break
        time.sleep(0.5)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    before = {t.number: t.params for t in open_study(cfg).trials if t.state.is_finished()}
    assert len(before) >= 2
    subprocess.run(args, check=True, capture_output=True)
    after = [t for t in open_study(cfg).trials if t.state.is_finished()]
    assert len(after) >= 6
    assert all(before[n] == t.params for t in after if (n := t.number) in before)


def test_vizier_sampler_names_its_extra_when_missing():
    """Without OSS Vizier installed, --sampler vizier says which extra to install."""
    try:
        import vizier  # noqa: F401
    except ImportError:
        from optimize.search import make_sampler

        with pytest.raises(ImportError, match=r"morphgym\[vizier\]"):
            make_sampler("vizier", 0)
    else:
        pytest.skip("vizier is installed here")


def crash(morph: Morphology) -> float:
    """Fails on every design."""
    raise RuntimeError(f"simulated crash at bicep {morph.bicep}")


def test_study_without_a_complete_trial_raises(tmp_path):
    """When every trial fails, search writes best.json and raises with the first trial's error."""
    cfg = SearchConfig(objective="expert", budget=3, out=tmp_path, sampler="random")
    with pytest.raises(
        SearchError,
        match=r"^all 3 trial\(s\) of study 'magic' failed; trial 0 raised "
        r"RuntimeError: simulated crash at bicep 0\.0 ",
    ):
        search(cfg, objective=crash)
    best = json.loads((tmp_path / "best.json").read_text())
    assert (best["complete"], best["failed"], best["best"]) == (0, 3, None)
    # best.json carries the resolved config, which reads back as the search's (out aside)
    assert SearchConfig.from_stored(best["config"], out=tmp_path) == cfg


def test_sqlite_storage_runs_and_resumes(tmp_path):
    """An SQLite URL in an existing folder holds the study; a rerun keeps its trials."""
    url = f"sqlite:///{tmp_path}/study.db"
    cfg = SearchConfig(objective="expert", budget=2, out=tmp_path, storage=url, top_k=1)
    assert search(cfg, objective=synthetic)["complete"] == 2
    bigger = SearchConfig(objective="expert", budget=3, out=tmp_path, storage=url, top_k=1)
    assert search(bigger, objective=synthetic)["complete"] == 3
    assert not (tmp_path / "study.journal").exists()


@pytest.mark.parametrize(
    ("url", "match"),
    [
        ("sqlite:////nonexistent/dir/x.db", r"the folder '/nonexistent/dir' .* does not exist"),
        ("not a url", r"'not a url' is not a database URL; expected e\.g\. sqlite:///"),
        ("postgresql://user:secret@127.0.0.1:1/db", r"'postgresql://user:\*\*\*@127.0.0.1:1/db'"),
    ],
)
def test_bad_storage_is_a_search_error(tmp_path, url, match):
    """A storage URL that cannot be opened raises SearchError naming it, password hidden."""
    with pytest.raises(SearchError, match=match) as caught:
        study_storage(tmp_path, url)
    assert "secret" not in str(caught.value)


#: Each evaluation flag and a value that differs from the default.
EVAL_FLAGS = [
    ("--eval.workers", "2"),
    ("--eval.envs-per-worker", "3"),
    ("--eval.image-size", "64"),
    ("--eval.precision", "bfloat16"),
    ("--eval.backend", "ray"),
]


def test_eval_flags_land_in_eval():
    """``magic optimize --eval.workers 2 --eval.image-size 64 …``: the settings land in ``eval``,
    with the search's mode and seed."""
    base = ["--objective", "expert", "--seed", "4"]
    nested = tyro.cli(SearchConfig, args=base + [a for f, v in EVAL_FLAGS for a in (f, v)])
    assert nested.eval == EvalConfig(
        mode="expert",
        episodes=20,
        seed=HELD_OUT_SEED + 4,
        workers=2,
        envs_per_worker=3,
        image_size=64,
        precision="bfloat16",
        backend="ray",
    )
    assert tyro.cli(SearchConfig, args=base) == SearchConfig(objective="expert", seed=4)


def test_old_flat_stored_config_loads_as_the_nested_one(tmp_path):
    """A study's stored config of before the nesting (the evaluation settings at the top, as
    runs/quick/search keeps it) loads to the same SearchConfig as the nested form of today."""
    policy = tmp_path / "policy"
    cfg = SearchConfig(
        policy=policy,
        budget=12,
        parallel=2,
        episodes=16,
        top_k=2,
        top_k_episodes=32,
        eval=EvalConfig(image_size=64, envs_per_worker=4),
    )
    old = {
        "policy": str(policy),
        "task": "reach",
        "objective": "onboard",
        "budget": 12,
        "parallel": 2,
        "sampler": "tpe",
        "episodes": 16,
        "pruner": "none",
        "min_resource": 4,
        "reduction_factor": 4,
        "top_k": 2,
        "top_k_episodes": 32,
        "study": "magic",
        "seed": 0,
        "image_size": 64,
        "workers": 1,
        "envs_per_worker": 4,
        "precision": "float32",
        "backend": "process",
    }
    stored = cfg.to_stored()
    assert stored["eval"]["image_size"] == 64 and "image_size" not in stored
    assert SearchConfig.from_stored(old) == SearchConfig.from_stored(stored) == cfg
    # the report's overrides win over what is stored; a key of another version is left out
    expert = SearchConfig.from_stored(old | {"trials": 3}, objective="expert", policy=None)
    assert expert.eval.mode == "expert" and expert.eval.image_size == 64
