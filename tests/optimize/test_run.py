"""magic run: the stages chained, and a rerun that skips finished work."""

import dataclasses
import json
import os
from pathlib import Path

import h5py
import numpy as np
import optuna
import pytest
import tyro

from morphgym import LINKS
from optimize.app.config import CollectSettings, SearchSettings, TrainSettings
from optimize.app.pipeline import PRESETS, RunConfig, RunError, _split_config, run
from optimize.search import study_storage

TINY = RunConfig(
    collect=CollectSettings(episodes=2, perturb_frames=2, image_size=24, workers=1),
    train=TrainSettings(steps=3, batch_size=8, device="cpu"),
    search=SearchSettings(budget=2, parallel=1, episodes=1, top_k=1, top_k_episodes=1),
)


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
        # every trial: its design (the sampler's draws), value and closed-loop final distance
        "trials": [
            {
                "morph": [round(t.params[k], 6) for k in LINKS],
                "value": t.value,
                "final_distance": t.user_attrs["diagnostics"]["reach"]["final"]["goal_distance"],
            }
            for t in optuna.load_study(
                study_name="magic", storage=study_storage(out / "search")
            ).trials
        ],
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
    assert len(search["trials"]) == len(want["trials"])
    for trial, pinned_trial in zip(search["trials"], want["trials"], strict=True):
        np.testing.assert_allclose(trial["morph"], pinned_trial["morph"], atol=1e-6)
        assert trial["value"] == pinned_trial["value"]
        assert trial["final_distance"] == pytest.approx(pinned_trial["final_distance"], rel=0.05)


@pytest.mark.slow
def test_pipeline_runs_and_resumes(tmp_path, capsys):
    """All stages produce their outputs; a second run skips each stage and says so."""
    cfg = dataclasses.replace(TINY, out=tmp_path)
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
        run(cfg.updated(train={"rotation_action": "delta"}))


def test_presets_and_config_files(tmp_path):
    """quick is the default; paper is the paper's scale, paper-faithful that with the paper's PRISM;
    a JSON file overrides fields."""
    assert _split_config([])[0] == PRESETS["quick"]
    paper, rest = _split_config(["--config", "paper", "--search.budget", "5"])
    assert paper.search.budget == 1000 and paper.search.parallel == 50
    assert paper.collect.image_size == 150
    for name in (
        "tiny",
        "quick",
        "small",
        "medium",
        "paper",
    ):  # the project's PRISM, beyond the paper
        preset = PRESETS[name]
        assert (preset.train.rotation_action, preset.collect.perturb_frames) == ("target", 32)
    faithful, _ = _split_config(["--config", "paper-faithful"])  # the paper's PRISM, its scale
    assert (faithful.train.rotation_action, faithful.collect.perturb_frames) == ("delta", 0)
    assert (
        faithful.updated(
            out=paper.out, train={"rotation_action": "target"}, collect={"perturb_frames": 32}
        )
        == paper
    )
    assert rest == ["--search.budget", "5"]
    path = tmp_path / "cfg.json"
    path.write_text(json.dumps({"budget": 7, "tasks": ["pick"]}))
    cfg, _ = _split_config([f"--config={path}"])
    assert cfg.search.budget == 7 and cfg.collect.tasks == ("pick",)
    path.write_text(json.dumps({"budgett": 7}))
    with pytest.raises(RunError, match=r"unknown fields \['budgett'\] in "):
        _split_config(["--config", str(path)])
    with pytest.raises(ValueError, match="non-empty subset"):
        CollectSettings(tasks=("fly",))


def test_nested_and_flat_config_files_are_the_same_run(tmp_path):
    """A JSON file may nest the fields as RunConfig does or use their flat names of before; an
    unknown nested name is an error that names it."""
    nested, flat = tmp_path / "nested.json", tmp_path / "flat.json"
    nested.write_text(
        json.dumps(
            {
                "out": "runs/x",
                "collect": {"tasks": ["reach", "pick"], "perturb_tasks": ["pick"]},
                "train": {"steps": 9},
                "search": {"task": "all", "episodes": 3},
            }
        )
    )
    flat.write_text(
        json.dumps(
            {
                "out": "runs/x",
                "tasks": ["reach", "pick"],
                "perturb_tasks": ["pick"],
                "train_steps": 9,
                "search_task": "all",
                "search_episodes": 3,
            }
        )
    )
    cfg = _split_config(["--config", str(nested)])[0]
    assert cfg == _split_config(["--config", str(flat)])[0]
    assert cfg == PRESETS["quick"].updated(
        out=Path("runs/x"),
        collect={"tasks": ("reach", "pick"), "perturb_tasks": ("pick",)},
        train={"steps": 9},
        search={"task": "all", "episodes": 3},
    )
    nested.write_text(json.dumps({"search": {"budgett": 7}}))
    with pytest.raises(RunError, match=r"unknown fields \['search.budgett'\] in "):
        _split_config(["--config", str(nested)])


def test_run_json_config_reads_back_as_a_config_file(tmp_path):
    """The resolved config run.json keeps (nested) is a config file of the same run."""
    cfg = PRESETS["paper-faithful"]
    path = tmp_path / "cfg.json"
    path.write_text(json.dumps(dataclasses.asdict(cfg), default=str))
    assert _split_config(["--config", str(path)])[0] == cfg


#: Each flat flag of before the nesting and its nested spelling, with a value that differs from the
#: quick preset's.
FLAT_AND_NESTED = [
    ("--tasks", "--collect.tasks", ["reach", "pick"]),
    ("--episodes", "--collect.episodes", ["7"]),
    ("--morph", "--collect.morph", ["human"]),
    ("--perturb-frames", "--collect.perturb-frames", ["0"]),
    ("--perturb-tasks", "--collect.perturb-tasks", ["pick"]),
    ("--image-size", "--collect.image-size", ["32"]),
    ("--workers", "--collect.workers", ["1"]),
    ("--backend", "--collect.backend", ["ray"]),
    ("--ray-address", "--collect.ray-address", ["auto"]),
    ("--train-steps", "--train.steps", ["8000"]),
    ("--batch-size", "--train.batch-size", ["16"]),
    ("--image-encoder", "--train.image-encoder", ["wide"]),
    ("--device", "--train.device", ["cpu"]),
    ("--rotation-action", "--train.rotation-action", ["delta"]),
    ("--search-task", "--search.task", ["all"]),
    ("--objective", "--search.objective", ["privileged"]),
    ("--sampler", "--search.sampler", ["random"]),
    ("--budget", "--search.budget", ["30"]),
    ("--parallel", "--search.parallel", ["1"]),
    ("--search-episodes", "--search.episodes", ["5"]),
    ("--top-k", "--search.top-k", ["1"]),
    ("--top-k-episodes", "--search.top-k-episodes", ["8"]),
    ("--storage", "--search.storage", ["sqlite:///x.db"]),
]


@pytest.mark.parametrize(("flat", "nested", "value"), FLAT_AND_NESTED, ids=lambda x: str(x))
def test_flat_flags_are_aliases_of_the_nested_ones(flat, nested, value):
    """``magic run --budget 30`` parses to the config of ``--search.budget 30``, and differs from
    the preset."""
    base = PRESETS["quick"]
    via_flat = tyro.cli(RunConfig, args=[flat, *value], default=base)
    assert via_flat == tyro.cli(RunConfig, args=[nested, *value], default=base) != base


def test_every_flat_name_has_its_alias():
    """The flat names a JSON file may use are exactly the aliases the flag test covers."""
    from optimize.app.config import _STAGES
    from optimize.app.flags import flat_names

    assert sorted(flat_names(_STAGES)) == sorted(
        f[2:].replace("-", "_") for f, _, _ in FLAT_AND_NESTED
    )


def test_run_sets_the_search_evaluator_and_pruner(tmp_path):
    """``magic run --search.eval.workers 3 --search.pruner halving``: the search stage's
    SearchConfig gets them, its image side stays the collection's; a config file may nest them."""
    from optimize.app.pipeline import search_config

    args = ["--search.eval.workers", "3", "--search.eval.precision", "bfloat16"]
    args += [
        "--search.pruner",
        "halving",
        "--search.min-resource",
        "2",
        "--collect.image-size",
        "48",
    ]
    cfg = tyro.cli(RunConfig, args=args, default=PRESETS["quick"])
    search = search_config(cfg, tmp_path / "policy", tmp_path / "search")
    assert (search.pruner, search.min_resource, search.rungs) == ("halving", 2, (2, 8, 16))
    assert (search.eval.workers, search.eval.precision, search.eval.image_size) == (
        3,
        "bfloat16",
        48,
    )
    assert search.eval.envs_per_worker == 8 and search.parallel == cfg.search.parallel
    path = tmp_path / "cfg.json"
    path.write_text(json.dumps({"search": {"pruner": "halving", "eval": {"workers": 3}}}))
    assert _split_config(["--config", str(path)])[0].search.eval.workers == 3
    path.write_text(json.dumps({"search": {"eval": {"workerz": 3}}}))
    with pytest.raises(RunError, match=r"unknown fields \['workerz'\] in EvalSettings"):
        _split_config(["--config", str(path)])
    # without them the search is the one of before: no pruner, one worker, 8 envs
    plain = search_config(PRESETS["quick"], tmp_path / "policy", tmp_path / "search")
    assert (plain.pruner, plain.eval.workers, plain.eval.envs_per_worker) == ("none", 1, 8)


def test_finished_pruned_search_is_skipped(tmp_path, capsys):
    """A search whose designs all ended, complete or pruned, is not searched again by a rerun."""
    from optimize.app.pipeline import StageTimer, search_stage

    cfg = TINY.updated(out=tmp_path, search={"pruner": "halving", "budget": 3})
    (tmp_path / "search").mkdir()
    best = tmp_path / "search" / "best.json"
    best.write_text(json.dumps({"complete": 1, "pruned": 2}))
    assert search_stage(cfg, tmp_path / "no-policy", StageTimer({})) == tmp_path / "search"
    assert "3 designs already evaluated" in capsys.readouterr().out
