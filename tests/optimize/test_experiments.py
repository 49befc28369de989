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

import optimize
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


def test_pooled_rates_count_every_seeds_episodes():
    """Pooling two seeds' rates counts their successes over all their episodes (3 of 8, not the
    mean of two intervals); two rates are apart only where their intervals do not overlap."""
    from optimize.evaluate import wilson_interval

    rows = [
        {"success": 0.25, "episodes": 4, "ci95": [0.0, 1.0], "timed": 0.2},
        {"success": 0.5, "episodes": 4, "ci95": [0.0, 1.0], "timed": 0.4},
    ]
    pooled = X.pool(rows)
    assert pooled["success"] == 3 / 8 and pooled["episodes"] == 8
    assert pooled["ci95"] == list(wilson_interval(3, 8)) and pooled["per_seed"] == [0.25, 0.5]
    assert pooled["timed"] == pytest.approx(0.3)
    assert X.pool(rows, per_row=False) == {k: pooled[k] for k in ("success", "ci95", "episodes")}
    low, high = (
        X.pool([{"success": 0.1, "episodes": 100}]),
        X.pool([{"success": 0.3, "episodes": 100}]),
    )
    assert X.separated(low, high) and X.separated(high, low)
    assert not X.separated(low, X.pool([{"success": 0.15, "episodes": 100}]))


@pytest.mark.parametrize(
    ("values", "last_rise", "flattened", "late_rise", "in_noise"),
    [
        ([0.1, 0.5, 0.3, 0.5, 0.2, 0.4], 2, True, 0.0, True),
        ([0.1, 0.2, 0.3], 3, False, 0.1, False),  # noise at 0.3 on 24 episodes: 0.094
        ([0.1, 0.3, 0.35], 3, False, 0.05, True),  # at 0.35: 0.097
        ([0.5, 0.5, 0.5, 0.5, 0.5, 0.51], 6, False, 0.01, True),  # creeping up: within noise
        ([0.4], 1, False, 0.4, False),  # one design: nothing to compare
        ([None, 0.2, None, None, None, 0.6, None], 6, False, 0.4, False),  # None: pruned
        ([None, 0.6, None, None, None, None], 2, True, 0.0, True),
    ],
)
def test_search_history_says_whether_the_running_best_flattened(
    tmp_path, values, last_rise, flattened, late_rise, in_noise
):
    """A search's complete trials in order, their running best, and "flattened" only where it did
    not rise over the last third of the designs (a one-design search has not flattened); its rise
    over the last third against one design's standard error at the best's level (here 24
    episodes), and "flat within the noise" only where that rise is below it."""
    import optuna

    from optimize.search import study_storage

    study = optuna.create_study(
        study_name="magic", storage=study_storage(tmp_path), direction="maximize"
    )
    space = {"torso": optuna.distributions.FloatDistribution(-0.1, 0.1)}
    for v in values:
        if v is None:  # a pruned trial: its rate at a rung, no value
            pruned = optuna.trial.TrialState.PRUNED
            trial = optuna.trial.create_trial(
                params={"torso": 0.0},
                distributions=space,
                state=pruned,
                intermediate_values={6: 0.9},
            )
        else:
            trial = optuna.trial.create_trial(params={"torso": 0.0}, distributions=space, value=v)
        study.add_trial(trial)
    study.add_trial(
        optuna.trial.create_trial(
            params={"torso": 0.0}, distributions=space, state=optuna.trial.TrialState.FAIL
        )
    )
    best = {"study": "magic", "objective": "onboard", "task": "reach", "score": "timed"}
    best["config"] = {"episodes": 24}
    (tmp_path / "best.json").write_text(json.dumps(best))
    history = X.search_history(tmp_path)
    assert history["values"] == values and history["designs"] == len(values)
    assert history["complete"] == sum(v is not None for v in values)
    assert history["running_best"][-1] == max(v for v in values if v is not None)
    assert (history["last_rise"], history["flattened"]) == (last_rise, flattened)
    assert history["score"] == "timed"
    top = history["running_best"][-1]
    assert history["episodes"] == 24
    assert history["noise"] == pytest.approx(math.sqrt(top * (1 - top) / 24))
    assert history["late_rise"] == pytest.approx(late_rise)
    assert history["flat_in_noise"] == in_noise
    line = X.history_line("the search", history)
    assert ("flattened" in line) == flattened and f"last rise at design {last_rise}" in line
    assert ("flat within the noise" in line) == (in_noise and not flattened), line
    assert ("not converged" in line) == (not in_noise), line


def test_top_designs_list_each_searchs_designs_with_their_lengths():
    """D's table of top designs: every search's re-evaluated designs in rank order, their link
    lengths in cm and the sum after the torso, then the human design's row."""
    short = Morphology.from_any({"bicep": -0.05, "forearm": -0.1})
    searches = {
        "reach": {"top_k": [{"trial": 4, "value": 0.5, "morph": short.to_dict()}]},
        "manipulation": {
            "top_k": [
                {"trial": 0, "value": 0.25, "morph": Morphology.human().to_dict()},
                {"trial": 7, "value": 0.125, "morph": short.to_dict()},
            ]
        },
    }
    rows, lines = X.top_designs(searches)
    assert [(d["rank"], d["trial"]) for d in rows["manipulation"]] == [(1, 0), (2, 7)]
    assert rows["reach"][0]["bicep [cm]"] == pytest.approx(30.0)  # 35 cm − 5 cm
    table = [line for line in lines if line.startswith("| ")]
    assert table[0].startswith("| search | rank | trial | value | torso |")
    assert table[1].startswith("| reach | 1 | 4 | 0.500 | 55.0 | 10.0 | 30.0 | 10.0 | 22.0 |")
    assert table[1].endswith("| 94.0 |")  # 109 cm after the torso, 15 cm shorter
    assert table[-1].startswith("| human |") and table[-1].endswith("| 109.0 |")
    assert len(table) == 1 + 3 + 1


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
            scale.timed_search_budget,
        ]

    for lower, upper in itertools.pairwise(order):
        small, large = sizes(X.SCALES[lower]), sizes(X.SCALES[upper])
        assert all(a <= b for a, b in zip(small, large, strict=True)), (lower, upper, small, large)


#: The base runs' numbers as each scale wrote them before they came from magic run's presets:
#: episodes, training steps, batch, image side, encoder, workers (= designs at once), budget,
#: search episodes, top k and its episodes. The searches of small and medium grew from the
#: presets' 20 and 40 designs to 60 and 120 (Scale.search, issue 13: long enough to
#: converge).
BASE_NUMBERS = {
    "tiny": (16, 30, 16, 32, "small", 2, 3, 2, 1, 4),
    "small": (5000, 30000, 64, 64, "small", 2, 60, 24, 3, 64),
    "medium": (10_000, 60_000, 64, 64, "small", 2, 120, 32, 3, 128),
    "paper": (125_000, 500_000, 256, 150, "wide", 50, 1000, 500, 10, 500),
}


@pytest.mark.parametrize("name", sorted(BASE_NUMBERS))
def test_base_run_is_the_preset_on_reach(name):
    """A scale's base run is magic run's preset of its name on reach, searched on reach, with the
    numbers the scale had of its own before."""
    from optimize.app.presets import PRESETS

    base = X.SCALES[name].base
    collect, train, search = base.collect, base.train, base.search
    assert (base.tasks, search.task, search.parallel) == (("reach",), "reach", collect.workers)
    assert (
        collect.episodes,
        train.steps,
        train.batch_size,
        collect.image_size,
        train.model.image_encoder,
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
    assert (cfg.train.rotation_action, cfg.perturb.frames) == ("target", 32)
    assert tiny.root == tmp_path / "tiny"
    paper = X.parse_args(None, ["--scale", "tiny", "--prism", "paper"])
    cfg = paper.base.updated(train={"steps": 7})
    assert (cfg.train.rotation_action, cfg.perturb.frames, cfg.train.steps) == (
        "delta",
        0,
        7,
    )
    assert paper.root == Path("runs/experiments/tiny-paper-prism")
    # D trains π_R's manipulation default (3× the steps) with the project's PRISM, the paper's
    # steps with the paper's PRISM and at the paper's scale
    small = X.SCALES["small"]
    assert small.multitask_train_steps == 18_000
    assert dataclasses.replace(small, prism="paper").multitask_train_steps == 6000
    assert X.SCALES["paper"].multitask_train_steps == 500_000
    # so do the targeted policies π^T (A and B)
    assert small.target_train_steps == 6000
    assert dataclasses.replace(small, prism="paper").target_train_steps == 2000
    assert X.SCALES["paper"].target_train_steps == 200_000
    assert paper.results == Path("docs/results")


def test_the_command_line_names_every_scale_and_refuses_others(capsys):
    """``--scale`` offers exactly the keys of SCALES; an unknown value exits with tyro's usage
    error naming it."""
    assert set(get_args(X.ScaleName)) == set(X.SCALES)
    with pytest.raises(SystemExit) as exit_info:
        X.parse_args(None, ["--scale", "huge"])
    assert exit_info.value.code == 2
    assert "huge" in capsys.readouterr().err


def test_the_final_evaluations_episodes_are_an_option():
    """``--eval-seed`` moves the final evaluations to other held-out episodes; the default lies
    10⁶ above the searches' first episode, and a seed among the demonstrations' is refused with
    the value named."""
    default = X.parse_args(None, ["--scale", "tiny"])
    assert default.eval_config("onboard").seed == X.FRESH_SEED == default.eval_seed
    assert X.FRESH_SEED == optimize.HELD_OUT_SEED + 1_000_000
    searched = X.parse_args(None, ["--scale", "tiny", "--eval-seed", "1000000"])
    assert searched.eval_config("privileged").seed == optimize.HELD_OUT_SEED
    assert searched.eval_config("privileged").episodes == default.eval_episodes
    with pytest.raises(optimize.OptimizeError, match=r"eval_seed must be >= 1000000.*got 999"):
        dataclasses.replace(default, eval_seed=999)


def test_the_experiments_own_search_budget_is_an_option():
    """``--search-budget`` sets the designs of the searches an experiment runs itself (C's, D's)
    in place of either scale budget; without it each keeps the scale's, and zero designs is
    refused with the value named."""
    small = X.parse_args(None, ["--scale", "small"])
    assert small.search_budget is None and small.base.search.budget == 60
    assert (small.timed_search_budget, small.multitask_search_budget) == (120, 120)
    paper = X.parse_args(None, ["--scale", "paper"])
    assert paper.timed_search_budget == paper.base.search.budget  # no timed_budget: the base's
    longer = X.parse_args(None, ["--scale", "small", "--search-budget", "200"])
    assert (longer.timed_search_budget, longer.multitask_search_budget) == (200, 200)
    assert longer.base.search.budget == 60  # the base run's search is A's and B's: unchanged
    with pytest.raises(optimize.OptimizeError, match=r"search_budget must be >= 1 design.*got 0"):
        dataclasses.replace(small, search_budget=0)
    with pytest.raises(optimize.OptimizeError, match=r"timed_budget must be >= 1 design.*got -3"):
        dataclasses.replace(small, timed_budget=-3)


def test_a_scale_resized_changes_its_preset_only(tmp_path):
    """``Scale.resized`` lays fields over the preset in order; the onboard scripts' command line
    (``chosen_scale``) sets the evaluation seed, the workers and the image side on top."""
    tiny = X.SCALES["tiny"]
    assert tiny.run == () and tiny.preset.collect.episodes == 16
    resized = tiny.resized(collect={"episodes": 8}, train={"steps": 20})
    resized = resized.resized(collect={"episodes": 9})
    assert (resized.preset.collect.episodes, resized.preset.train.steps) == (9, 20)
    assert resized.preset.collect.image_size == tiny.preset.collect.image_size == 32
    chosen = X.chosen_scale(resized, 1_000_007, 1, image_size=24)
    assert (chosen.image_size, chosen.workers, chosen.preset.collect.episodes) == (24, 1, 9)
    config = chosen.eval_config("privileged")
    assert (config.mode, config.seed, config.workers, config.image_size) == (
        "privileged",
        1_000_007,
        1,
        24,
    )
    assert X.chosen_scale(tiny, 1_000_000, 2).image_size == 32
    with pytest.raises(optimize.OptimizeError, match="eval_seed must be >= 1000000"):
        X.chosen_scale(tiny, 5, 2)
    assert X.run_folders(None, "onboard_reach", "tiny") == (
        Path("runs/onboard_reach/tiny"),
        Path("docs/results"),
    )
    assert X.run_folders(tmp_path, "onboard_reach", "tiny-24px") == (
        tmp_path / "tiny-24px",
        tmp_path / "results",
    )


def test_an_arms_config_is_the_papers_prism_with_its_fields():
    """``arm_config``: the scale's steps times the arm's factor (or its own steps), its batch, the
    arm's PRISM fields over PRISMConfig's defaults, snapshots along the steps; the data keys are
    not the training's and an unknown key is an error."""
    from prism import PRISMConfig

    scale = X.SCALES["tiny"].resized(train={"steps": 20})
    out = Path("x")
    plain = X.arm_config({}, scale, 3, out)
    assert plain == PRISMConfig(
        out=out, steps=20, batch_size=16, seed=3, progress=False, resume=True
    )
    arm = {
        "rotation_action": "target",
        "perturb_frames": 32,
        "perturb_tasks": ("reach",),
        "collect": {"noise_xyz": 0.005},
        "dagger": {"rounds": 1},
        "steps_factor": 3,
        "snapshots": 6,
        "model": {"coord_channels": True},
        "augment": {"shift": 4},
    }
    cfg = X.arm_config(arm, scale, 0, out)
    assert (cfg.steps, cfg.snapshot_every, cfg.rotation_action) == (60, 10, "target")
    assert cfg.model.coord_channels and cfg.augment.shift == 4
    assert cfg.augment.prob == plain.augment.prob  # the other augment fields stay the paper's
    assert X.arm_config({"steps": 7, "hold_weight": 0.3}, scale, 0, out).steps == 7
    with pytest.raises(TypeError, match="perturb_frame"):
        X.arm_config({"perturb_frame": 32}, scale, 0, out)


def test_an_onboard_result_records_its_scale():
    """``result_payload``: the scale's preset sizes, evaluation episodes and the script's own,
    then the evaluation seed, the script's keys, the wall and the rows."""
    scale = X.chosen_scale(X.SCALES["tiny"].resized(collect={"episodes": 8}), 1_000_007, 2)
    payload = X.result_payload("onboard_x", scale, {"designs": 1}, [{"arm": "paper"}], 0.0, a=1)
    assert list(payload) == [
        "experiment",
        "scale",
        "eval_seed",
        "a",
        "wall_min",
        "written",
        "rows",
    ]
    assert payload["scale"] == {
        "episodes": 8,
        "steps": 30,
        "batch_size": 16,
        "image_size": 32,
        "eval_episodes": 4,
        "designs": 1,
        "name": "tiny",
    }
    assert (payload["eval_seed"], payload["rows"]) == (1_000_007, [{"arm": "paper"}])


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
        assert result["train_seeds"] == 2
        for row in result["rows"]:
            rates = [
                v
                for k, v in row.items()
                if k.startswith("π") and "timed" not in k and isinstance(v, float)
            ]
            assert rates and all(0.0 <= v <= 1.0 for v in rates), row
            # each rate is k of the held-out episodes (4 at tiny) of both training seeds pooled
            n = result["scale"]["eval_episodes"] * 2
            assert all(abs(v * n - round(v * n)) < 1e-9 for v in rates), (n, row)
        # every search's history: a value per design, the running best, and a figure of them
        for history in result["searches"].values():
            assert history["designs"] == 3 == len(history["running_best"])
            assert history["running_best"][-1] == max(history["values"])
        assert (tmp_path / "out" / f"{name}_searches.png").stat().st_size > 10_000
        assert "designs, best" in (tmp_path / "out" / f"{name}.md").read_text()
    c = json.loads((tmp_path / "out" / "c_privileged_objective.json").read_text())
    assert [r["design"] for r in c["rows"]] == ["π_R-optimised", "π_P-optimised", "human"]
    # C's searches scored the timed rate: at most the success rate, the same for both branches
    assert c["score"] == "timed" and {h["score"] for h in c["searches"].values()} == {"timed"}
    for r in c["rows"]:
        assert 0.0 <= r["π_R timed"] <= r["π_R success"] and r["π_P timed"] <= r["π_P success"]
    # the second training seed trained its own policy on the base run's data
    second = json.loads((tmp_path / "runs/tiny/base/policy-s1/config.json").read_text())
    assert second["seed"] == 1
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
    # π^T trained the steps its json says: 3× target_steps with the project's PRISM
    targeted = json.loads((tmp_path / "runs/tiny/targeted/human/n8/policy/config.json").read_text())
    assert targeted["steps"] == a["scale"]["target_train_steps"] == 3 * a["scale"]["target_steps"]
    # the second script found the base run of the first one on disk
    assert "already in" in logs["a_surrogate_fidelity"]
    assert "skipping" in logs["a_surrogate_fidelity"]

    # --search-budget resumes C's two finished searches to more designs; the base run's search,
    # whose design A and B read, keeps the scale's budget
    script = next((ROOT / "examples").glob("exp_c_privileged_objective.py"))
    proc = subprocess.run(
        [sys.executable, str(script), *args, "--search-budget", "4"],
        env=env,
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert proc.stdout.count("resuming study") == 2, proc.stdout[-3000:]
    longer = json.loads((tmp_path / "out" / "c_privileged_objective.json").read_text())
    assert [h["designs"] for h in longer["searches"].values()] == [4, 4]
    for name, history in longer["searches"].items():  # the first 3 designs are the same trials
        assert history["values"][:3] == c["searches"][name]["values"], name
    assert json.loads((tmp_path / "runs/tiny/base/search/best.json").read_text())["complete"] == 3

    # Evaluations are kept beside the policy: C's score of the human design is A's, read back; a
    # changed checkpoint is evaluated afresh.
    scale, policy, human = (
        X.parse_args(None, args),
        tmp_path / "runs/tiny/base/policy",
        Morphology.human(),
    )
    cached = policy / "evals" / f"human_reach_onboard_{scale.eval_episodes}_{X.FRESH_SEED}.json"
    saved = json.loads(cached.read_text())
    assert saved["result"]["success"] == c["rows"][2]["π_R per seed"][0]
    assert c["rows"][2]["π_R success"] == a["rows"][0]["π_R"]  # pooled over the same two seeds
    saved["result"]["success"] = 0.123  # a value no 4-episode evaluation gives
    cached.write_text(json.dumps(saved))
    assert X.success(scale, policy, human)["success"] == 0.123
    checkpoint = policy / "checkpoint.pt"
    os.utime(checkpoint, ns=(checkpoint.stat().st_atime_ns, checkpoint.stat().st_mtime_ns + 10**9))
    assert X.success(scale, policy, human)["success"] == c["rows"][2]["π_R per seed"][0]
