"""The notebook-style example runs top to bottom, as a script, at its own (tiny) sizes."""

import dataclasses
import json
import os
import re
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


def test_onboard_reach_experiment_writes_its_results(tmp_path):
    """`exp_onboard_reach.py --scale tiny`: collection, training, held-out scores, md/json/png and
    the issue's last line; a rerun resumes everything from disk."""
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    command = [sys.executable, str(EXAMPLES / "exp_onboard_reach.py"), "--scale", "tiny"]
    command += ["--runs", str(tmp_path), "--eval-seed", "1000007"]
    first = subprocess.run(command, env=env, capture_output=True, text=True, timeout=600)
    assert first.returncode == 0, first.stderr[-3000:]
    last = first.stdout.strip().splitlines()[-1]
    assert re.fullmatch(
        r"onboard reach: human \d\.\d{3} random \d\.\d{3} privileged \d\.\d{3}", last
    )
    results = json.loads((tmp_path / "results" / "onboard_reach.json").read_text())
    paper, row = results["rows"]  # row 0 and the default arm
    assert paper["arm"] == "paper" and paper["config"] == {}
    assert row["arm"] == "perturb-32-target" and results["eval_seed"] == 1000007
    assert row["config"]["rotation_action"] == "target"
    assert row["human"]["episodes"] == 2 and row["random"]["episodes"] == 2  # 1 design × 2
    assert row["human"]["final_distance_mm"] > 0  # the diagnostics reach the table
    table = (tmp_path / "results" / "onboard_reach.md").read_text()
    assert "| paper | 0 |" in table and "| perturb-32-target | 0 |" in table
    assert (tmp_path / "results" / "onboard_reach.png").stat().st_size > 1000
    assert (tmp_path / "results" / "onboard_reach_episode.png").stat().st_size > 1000
    again = subprocess.run(command, env=env, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0 and "training" not in again.stdout  # resumed: nothing retrained
    assert again.stdout.strip().splitlines()[-1] == last


def test_onboard_manipulation_experiment_writes_its_results(tmp_path):
    """`exp_onboard_manip.py --scale tiny`: four tasks collected once, one network, π_R and π_P per
    task on the human design, md/json/png and the last line; a rerun resumes from disk."""
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    command = [sys.executable, str(EXAMPLES / "exp_onboard_manip.py"), "--scale", "tiny"]
    command += ["--runs", str(tmp_path), "--arms", "perturb-32-target", "--workers", "1"]
    command += ["--image-size", "24"]  # the tiny scale's is 32: data, training and scores follow
    first = subprocess.run(command, env=env, capture_output=True, text=True, timeout=600)
    assert first.returncode == 0, first.stderr[-3000:]
    last = first.stdout.strip().splitlines()[-1]
    assert re.fullmatch(
        r"onboard manipulation: pick \d\.\d{3} place \d\.\d{3} close \d\.\d{3} mean \d\.\d{3}", last
    )
    results = json.loads((tmp_path / "results" / "onboard_manip.json").read_text())
    (row,) = results["rows"]
    assert row["arm"] == "perturb-32-target" and row["config"]["rotation_action"] == "target"
    assert results["scale"]["image_size"] == 24
    collected = json.loads((tmp_path / "tiny" / "data" / "pick" / "collect.json").read_text())
    assert collected["image_size"] == 24
    for task in ("reach", "pick", "place", "close"):
        assert row[task]["episodes"] == 2 and row[f"{task} π_P"]["episodes"] == 2
        assert (tmp_path / "tiny" / "data" / task / "summary.json").exists()
    assert (tmp_path / "tiny" / "data" / "reach-perturbed").is_dir()
    assert "object_lift" in row["pick"]["final"]  # the task's own terms say why episodes failed
    assert row["manipulation"]["episodes"] == 6  # pick, place and close pooled
    wins = sum(row[t]["wins"] for t in ("pick", "place", "close"))
    assert row["manipulation"]["success"] == wins / 6
    table = (tmp_path / "results" / "onboard_manip.md").read_text()
    assert "| perturb-32-target | 0 | 20 |" in table
    assert (tmp_path / "results" / "onboard_manip.png").stat().st_size > 1000
    again = subprocess.run(command, env=env, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0 and "training" not in again.stdout  # resumed: nothing retrained
    assert again.stdout.strip().splitlines()[-1] == last
    # a second seed, and the two networks acting as one; seed 0 is read back from disk
    command += ["--seeds", "0", "1", "--ensemble", "--name", "ensemble"]
    both = subprocess.run(command, env=env, capture_output=True, text=True, timeout=600)
    assert both.returncode == 0, both.stderr[-3000:]
    assert both.stdout.count("training") == 1  # seed 1 only
    results = json.loads((tmp_path / "results" / "ensemble.json").read_text())
    zero, one, ensemble = results["rows"]
    assert (zero["seed"], one["seed"], ensemble["seed"]) == (0, 1, "0+1")
    assert zero["pick"] == row["pick"]  # the cached evaluation of seed 0
    assert ensemble["arm"] == "perturb-32-target+ensemble"
    assert ensemble["config"]["ensemble"] == [0, 1]
    assert ensemble["train_min"] == pytest.approx(zero["train_min"] + one["train_min"])
    members = json.loads((Path(ensemble["policy"]) / "ensemble.json").read_text())["members"]
    assert members == [str(Path(zero["policy"]).resolve()), str(Path(one["policy"]).resolve())]
    assert all(ensemble[t]["episodes"] == 2 for t in ("reach", "pick", "place", "close"))
    assert (
        "| perturb-32-target+ensemble | 0+1 | 20 |"
        in (tmp_path / "results" / "ensemble.md").read_text()
    )
    # a chunked arm: one training, scored with the temporal ensemble, the first action, m = -0.5
    command = [*command[: command.index("--seeds")], "--name", "chunk"]
    command[command.index("perturb-32-target")] = "perturb-all-target-3x-chunk8"
    chunked = subprocess.run(command, env=env, capture_output=True, text=True, timeout=600)
    assert chunked.returncode == 0, chunked.stderr[-3000:]
    assert chunked.stdout.count("training") == 1
    rows = json.loads((tmp_path / "results" / "chunk.json").read_text())["rows"]
    arm = "perturb-all-target-3x-chunk8"
    assert [r["arm"] for r in rows] == [arm, f"{arm}@first", f"{arm}@m-0.5"]
    assert len({r["policy"] for r in rows}) == 1  # the same network acting three ways
    assert [r["config"].get("chunk_execute") for r in rows] == [None, "first", None]
    assert [r["config"].get("chunk_m") for r in rows] == [None, None, -0.5]
    evals = sorted(p.name for p in (Path(rows[0]["policy"]) / "evals").glob("human_pick_onboard*"))
    assert evals == [
        "human_pick_onboard_2_1000000.json",
        "human_pick_onboard_first_2_1000000.json",
        "human_pick_onboard_m-0.5_2_1000000.json",
    ]
    # an arm with snapshots on two seeds: networks chosen by validation episodes of their own
    command[command.index(arm)] = "perturb-all-target-3x-select"
    command[command.index("chunk")] = "select"
    picked = subprocess.run(
        [*command, "--seeds", "0", "1"], env=env, capture_output=True, text=True, timeout=600
    )
    assert picked.returncode == 0, picked.stderr[-3000:]
    rows = json.loads((tmp_path / "results" / "select.json").read_text())["rows"]
    arm = "perturb-all-target-3x-select"
    ways = ["", "@best", "@per-task"]
    assert [r["arm"] for r in rows] == [arm + w for w in ways * 2] + [f"{arm}@per-task-seeds"]
    assert [r["seed"] for r in rows] == [0, 0, 0, 1, 1, 1, "0+1"]
    run = Path(rows[0]["policy"])
    kept = sorted(p.name for p in (run / "snapshots").iterdir())
    assert kept == [f"step-{10 * i:06d}" for i in range(1, 7)]  # 60 steps, six kept
    for row in rows[1:3]:  # seed 0's choices are its own kept steps
        assert {Path(p).parent for p in row["policy"].values()} == {run / "snapshots"}
        assert sorted(row["selection"]["validation"]) == [f"s0/{k}" for k in kept]
        assert row["selection"]["validation_seed"] == 3_000_000
    assert len(set(rows[1]["policy"].values())) == 1  # @best: one network for every task
    validated = (run / "snapshots" / kept[0] / "evals").glob("human_*_onboard_2_3000000.json")
    assert len(list(validated)) == 4  # every task validated, apart from the test seeds
    pooled = rows[-1]["selection"]["validation"]
    assert sorted(pooled) == sorted([f"s0/{k}" for k in kept] + [f"s1/{k}" for k in kept])
    assert all(rows[-1][t]["episodes"] == 2 for t in ("reach", "pick", "place", "close"))
    assert (tmp_path / "results" / "select_select.png").stat().st_size > 1000


def _load(script):
    """``examples/exp_onboard_<script>.py`` as the module ``exp_<script>``."""
    import importlib.util

    path = EXAMPLES / f"exp_onboard_{script}.py"
    spec = importlib.util.spec_from_file_location(f"exp_{script}", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[f"exp_{script}"] = module  # its dataclasses look their module up
    spec.loader.exec_module(module)
    return module


def _config(module, arm, scale):
    """The PRISM run of the script's ``arm`` at ``scale`` (seed 0)."""
    from optimize.experiments import arm_config

    return arm_config(module.ARMS[arm], scale, 0, Path("x"))


#: Each onboard script's sizes at each scale: demonstrations a task, steps, batch, image side,
#: evaluation episodes and the script's own (random designs and default arm; DAgger rollouts), as
#: their own scale classes had them before they were values of optimize.experiments.Scale.
ONBOARD_SIZES = {
    "reach": {
        "tiny": (8, 20, 16, 32, 2, 1, "perturb-32-target"),
        "quick": (1000, 4000, 64, 64, 64, 8, "perturb-32-target"),
        "small": (5000, 10000, 64, 64, 64, 8, "perturb-32-target-3x"),
    },
    "manip": {
        "tiny": (3, 20, 16, 32, 2, 2),
        "small": (300, 6000, 64, 64, 64, 128),
        "medium": (1000, 12_000, 64, 64, 128, 128),
    },
}


@pytest.mark.parametrize("script", sorted(ONBOARD_SIZES))
def test_onboard_scales_keep_their_sizes(script):
    """The onboard scripts' scales have the sizes their own scale classes had."""
    from optimize.experiments import chosen_scale

    module = _load(script)
    assert sorted(module.SCALES) == sorted(ONBOARD_SIZES[script])
    for name, numbers in ONBOARD_SIZES[script].items():
        scale = chosen_scale(module.SCALES[name], 1_000_000, 2)
        preset = scale.preset
        sizes = (
            preset.collect.episodes,
            preset.train.steps,
            preset.train.batch_size,
            scale.image_size,
            scale.eval_episodes,
        )
        if script == "reach":
            sizes += (scale.extra_designs, module.DEFAULT_ARMS[name])
        else:
            sizes += (scale.dagger_episodes,)
        assert sizes == numbers, name


def test_manipulation_image_size_is_checked():
    """A bad --image-size names the value and the range."""
    module = _load("manip")
    with pytest.raises(ValueError, match=r"--image-size 8 must lie in 16 … 512"):
        module.Args(image_size=8)


def test_manipulation_arms_and_scales():
    """The encoder arms train the default arm with another encoder R; medium is experiment D's."""
    module = _load("manip")
    from optimize.experiments import SCALES

    scale = module.SCALES["medium"]
    steps = scale.preset.train.steps
    assert (scale.preset.collect.episodes, steps) == (1000, SCALES["medium"].multitask_steps)
    base = _config(module, module.DEFAULT_ARM, scale)
    keypoint = _config(module, "perturb-all-target-3x-keypoint", scale)
    coord = _config(module, "perturb-all-target-3x-coord", scale)
    assert (base.model.image_encoder, keypoint.model.image_encoder) == ("small", "keypoint")
    assert coord.model.coord_channels and not base.model.coord_channels
    film = _config(module, "perturb-all-target-3x-film", scale)
    assert film.model.task_film and not base.model.task_film and film.steps == base.steps
    shift = _config(module, "perturb-all-target-3x-shift", scale)
    assert (shift.augment.shift, base.augment.shift) == (4, 0) and shift.steps == base.steps
    assert shift.augment.prob == base.augment.prob  # the paper's occlusion stays on
    joints = _config(module, "perturb-all-target-3x-joints", scale)
    assert (joints.model.onboard_state, base.model.onboard_state) == (("joints",), ())
    ema = _config(module, "perturb-all-target-3x-ema", scale)
    assert (ema.ema_decay, base.ema_decay) == (0.999, 0.0) and ema.steps == base.steps
    cosine = _config(module, "perturb-all-target-3x-cosine", scale)
    assert (cosine.lr_schedule, base.lr_schedule) == ("cosine", "constant")
    assert cosine.steps == base.steps and cosine.ema_decay == 0.0
    wd = _config(module, "perturb-all-target-3x-wd", scale)
    assert (wd.weight_decay, base.weight_decay) == (0.1, 0.0) and wd.steps == base.steps
    straight = _config(module, "perturb-all-target-4x-ema", scale)
    assert straight.steps == 4 * steps and straight.ema_decay == 0.999
    assert keypoint.steps == base.steps == 3 * steps
    same = ("perturb_frames", "perturb_tasks", "perturb_labels")  # what chooses the data
    for arm in (
        "perturb-all-target-3x-keypoint",
        "perturb-all-target-3x-coord",
        "perturb-all-target-3x-film",
        "perturb-all-target-3x-shift",
        "perturb-all-target-3x-joints",
        "perturb-all-target-3x-cosine",
        "perturb-all-target-4x-ema",
        "perturb-all-target-3x-wd",
    ):
        assert {k: module.ARMS[arm].get(k) for k in same} == {
            k: module.ARMS[module.DEFAULT_ARM].get(k) for k in same
        }
    # 96 perturbed frames: the default arm's training on 3x its perturbed frames
    more = module.ARMS["perturb96-all-target-3x"]
    assert {k: v for k, v in more.items() if k != "perturb_frames"} == {
        k: v for k, v in module.ARMS[module.DEFAULT_ARM].items() if k != "perturb_frames"
    }
    assert (more["perturb_frames"], module.ARMS[module.DEFAULT_ARM]["perturb_frames"]) == (96, 32)
    assert _config(module, "perturb96-all-target-3x", scale) == base


def test_manipulation_chunk_arm_is_the_default_arm_with_chunks():
    """`perturb-all-target-3x-chunk8`: the default arm's data and training, a head of 8 actions."""
    module = _load("manip")
    scale = module.SCALES["medium"]
    base = _config(module, module.DEFAULT_ARM, scale)
    chunk = _config(module, "perturb-all-target-3x-chunk8", scale)
    assert (chunk.model.action_chunk, base.model.action_chunk) == (8, 1)
    assert chunk == dataclasses.replace(base, model=dataclasses.replace(base.model, action_chunk=8))
    fields = module.ARMS["perturb-all-target-3x-chunk8"]
    assert {k: v for k, v in fields.items() if k != "model"} == module.ARMS[module.DEFAULT_ARM]


def test_manipulation_select_arm_is_the_default_arm_with_snapshots():
    """`perturb-all-target-3x-select`: the default arm's training, six kept steps; its validation
    seeds must stay apart from the test seeds."""
    module = _load("manip")
    scale = module.SCALES["small"]
    base = _config(module, module.DEFAULT_ARM, scale)
    select = _config(module, "perturb-all-target-3x-select", scale)
    assert (select.snapshot_every, base.snapshot_every) == (3 * scale.preset.train.steps // 6, 0)
    assert select == dataclasses.replace(base, snapshot_every=select.snapshot_every)
    with pytest.raises(ValueError, match=r"--select-seed 1000500 lies within 10⁶ of"):
        module.Args(select_seed=1_000_500)


def test_chosen_rows_take_the_most_validation_wins():
    """`best` takes one step for every task by its pooled wins over pick, place and close;
    `per-task` each task's own; ties go to the later step. The row keeps what it chose from."""
    module = _load("manip")
    wins = {  # reach, pick, place, close wins of three kept steps (of 4 episodes each)
        "s0/step-000010": (4, 0, 3, 1),
        "s0/step-000020": (1, 2, 0, 2),
        "s0/step-000030": (0, 2, 1, 2),
    }
    candidates = {
        key: {"policy": f"/runs/{key}"}
        | {t: {"wins": w, "success": w / 4} for t, w in zip(module.TASKS, row, strict=True)}
        for key, row in wins.items()
    }
    base = {"arm": "a", "seed": 0, "config": {"x": 1}, "pick": {"wins": 9}, "steps": 30}
    validation = module.EvalConfig(episodes=4, seed=3_000_000)
    best = module.chosen_row(base, candidates, "best", validation)
    # pooled pick+place+close: 4, 4 and 5 -> the last step
    assert best["policy"] == dict.fromkeys(module.TASKS, "/runs/s0/step-000030")
    assert best["arm"] == "a@best" and best["config"] == {"x": 1, "choice": "best"}
    assert "pick" not in best and best["steps"] == 30  # the base's results are not carried over
    per_task = module.chosen_row(base | {"arm": "a@raw"}, candidates, "per-task", validation)
    assert per_task["arm"] == "a@per-task"
    assert per_task["selection"]["chosen"] == {
        "reach": "s0/step-000010",
        "pick": "s0/step-000030",  # tied with step 20: the later
        "place": "s0/step-000010",
        "close": "s0/step-000030",
    }
    assert per_task["selection"]["validation"]["s0/step-000020"]["pick"] == 0.5
    assert per_task["selection"]["validation_seed"] == 3_000_000
    seeds = module.chosen_row(base, candidates, "per-task", validation, "@per-task-seeds")
    assert seeds["arm"] == "a@per-task-seeds"


def test_manipulation_coord_ema_arms_combine_two_levers():
    """`perturb-all-target-3x-coord-ema` is the coordinate arm with the average; its -finetune
    arm continues it for the scale's steps, as the restart with the average does the -ema arm."""
    module = _load("manip")
    scale = module.SCALES["small"]
    coord = _config(module, "perturb-all-target-3x-coord", scale)
    both = _config(module, "perturb-all-target-3x-coord-ema", scale)
    assert both == dataclasses.replace(coord, ema_decay=0.999)
    fields = module.ARMS["perturb-all-target-3x-coord-ema-finetune"]
    assert fields["start"] == "perturb-all-target-3x-coord-ema" and "dagger" not in fields
    assert {k: v for k, v in fields.items() if k != "start"} == module.ARMS[fields["start"]]
