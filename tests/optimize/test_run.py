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
from optimize.app.config import RUN_OWNED, RunConfig, RunError
from optimize.app.pipeline import _split_config, run
from optimize.app.presets import PRESETS
from optimize.search import study_storage

TINY = RunConfig().updated(
    collect={"episodes": 2, "image_size": 24, "workers": 1},
    perturb={"frames": 2},
    train={"steps": 3, "batch_size": 8, "device": "cpu"},
    search={"budget": 2, "parallel": 1, "episodes": 1, "top_k": 1, "top_k_episodes": 1},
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
    assert paper.collect.image_size == 150 and paper.train.model.image_encoder == "wide"
    for name in ("tiny", "quick", "small", "medium", "paper"):  # the project's PRISM
        preset = PRESETS[name]
        assert (preset.train.rotation_action, preset.perturb.frames) == ("target", 32)
    faithful, _ = _split_config(["--config", "paper-faithful"])  # the paper's PRISM, its scale
    assert (faithful.train.rotation_action, faithful.perturb.frames) == ("delta", 0)
    restored = faithful.updated(
        out=paper.out, train={"rotation_action": "target"}, perturb={"frames": 32}
    )
    assert restored == paper
    assert rest == ["--search.budget", "5"]
    path = tmp_path / "cfg.json"
    path.write_text(json.dumps({"search": {"budget": 7}, "tasks": ["pick"]}))
    cfg, _ = _split_config([f"--config={path}"])
    assert cfg.search.budget == 7 and cfg.tasks == ("pick",)
    path.write_text(json.dumps({"budget": 7}))
    with pytest.raises(RunError, match=r"unknown fields \['budget'\] in "):
        _split_config(["--config", str(path)])
    with pytest.raises(RunError, match=r"tasks \['fly'\].*subsets of"):
        RunConfig(tasks=("fly",))


def test_config_file_nests_as_the_run_config(tmp_path):
    """A JSON file nests its fields as RunConfig holds the stage configs, to any depth; an
    unknown nested name is an error that names it."""
    nested = tmp_path / "nested.json"
    nested.write_text(
        json.dumps(
            {
                "out": "runs/x",
                "tasks": ["reach", "pick"],
                "perturb_tasks": ["pick"],
                "train": {"steps": 9, "model": {"image_encoder": "wide"}},
                "search": {"task": "all", "episodes": 3, "eval": {"workers": 3}},
            }
        )
    )
    cfg = _split_config(["--config", str(nested)])[0]
    assert (cfg.out, cfg.tasks, cfg.perturbed_tasks()) == (
        Path("runs/x"),
        ("reach", "pick"),
        ["pick"],
    )
    assert (cfg.train.steps, cfg.train.model.image_encoder, cfg.search.eval.workers) == (
        9,
        "wide",
        3,
    )
    nested.write_text(json.dumps({"search": {"eval": {"workerz": 3}}}))
    with pytest.raises(RunError, match=r"unknown fields \['search.eval.workerz'\] in "):
        _split_config(["--config", str(nested)])


def test_run_json_config_reads_back_as_a_config_file(tmp_path):
    """The config run.json keeps (nested) is a config file of the same run."""
    cfg = PRESETS["paper-faithful"]
    path = tmp_path / "cfg.json"
    path.write_text(json.dumps(dataclasses.asdict(cfg), default=str))
    assert _split_config(["--config", str(path)])[0] == cfg


@pytest.mark.parametrize(
    ("flag", "value", "field"),
    [
        ("--collect.max-attempts", "5", ("collect", "max_attempts")),
        ("--collect.noise-xyz", "0.01", ("collect", "noise_xyz")),
        ("--perturb.labels", "next", ("perturb", "labels")),
        ("--train.lr", "0.001", ("train", "lr")),
        ("--train.model.image-encoder", "keypoint", ("train", "model", "image_encoder")),
        ("--train.augment.prob", "0.25", ("train", "augment", "prob")),
        ("--search.sampler", "random", ("search", "sampler")),
        ("--search.eval.precision", "bfloat16", ("search", "eval", "precision")),
        ("--report.video-steps", "7", ("report", "video_steps")),
    ],
)
def test_every_stage_option_is_a_run_flag(flag, value, field):
    """An option of a stage's own config is ``magic run``'s flag under the stage's name: nothing
    copies it."""
    cfg = tyro.cli(RunConfig, args=[flag, value], default=PRESETS["quick"])
    got = cfg
    for name in field:
        got = getattr(got, name)
    assert str(got) == value and cfg != PRESETS["quick"]


@pytest.mark.parametrize(
    ("stage", "name"), [(s, n) for s, owned in RUN_OWNED.items() for n in owned]
)
def test_run_owned_fields_are_errors(stage, name):
    """A stage field the run sets (its folders, seed, task, policy) is an error naming it."""
    value = {"task": "reach", "seed": 3, "workers": 5, "resume": True}.get(name, "elsewhere")
    with pytest.raises(RunError, match=rf"{stage}\.{name}=.* is the run's"):
        PRESETS["quick"].updated(**{stage: {name: value}})


def test_run_sets_the_search_evaluator_and_pruner(tmp_path):
    """``magic run --search.eval.workers 3 --search.pruner halving``: the search stage's
    SearchConfig gets them, its image side stays the collection's."""
    args = ["--search.eval.workers", "3", "--search.eval.precision", "bfloat16"]
    args += ["--search.pruner", "halving", "--search.min-resource", "2"]
    args += ["--collect.image-size", "48"]
    cfg = tyro.cli(RunConfig, args=args, default=PRESETS["quick"])
    search = cfg.search_config(tmp_path / "policy", tmp_path / "search")
    assert (search.pruner, search.min_resource, search.rungs) == ("halving", 2, (2, 8, 16))
    assert (search.eval.workers, search.eval.precision, search.eval.image_size) == (
        3,
        "bfloat16",
        48,
    )
    assert search.eval.envs_per_worker == 8 and search.parallel == cfg.search.parallel
    assert (search.policy, search.out, search.seed) == (tmp_path / "policy", tmp_path / "search", 0)
    # without them the search is the one of before: no pruner, one worker, 8 envs
    plain = PRESETS["quick"].search_config(tmp_path / "policy")
    assert (plain.pruner, plain.eval.workers, plain.eval.envs_per_worker) == ("none", 1, 8)
    assert plain.out == PRESETS["quick"].out / "search"


def test_finished_pruned_search_is_skipped(tmp_path, capsys):
    """A search whose designs all ended, complete or pruned, is not searched again by a rerun."""
    from optimize.app.pipeline import StageTimer, search_stage

    cfg = TINY.updated(out=tmp_path, search={"pruner": "halving", "budget": 3})
    (tmp_path / "search").mkdir()
    best = tmp_path / "search" / "best.json"
    best.write_text(json.dumps({"complete": 1, "pruned": 2}))
    assert search_stage(cfg, tmp_path / "no-policy", StageTimer({})).out == tmp_path / "search"
    assert "3 designs already evaluated" in capsys.readouterr().out
