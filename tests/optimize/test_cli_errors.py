"""What a user of the magic command trips over: bad inputs and failed studies end in one line."""

import pytest

from optimize.app.pipeline import main as run_main
from optimize.search import main as optimize_main


def test_missing_policy_is_refused_before_the_study(tmp_path, capsys):
    """--policy of a missing path exits 2 with one line naming it, and opens no study."""
    missing = tmp_path / "nonexistent"
    out = tmp_path / "search"
    args = ["--policy", str(missing), "--task", "reach", "--budget", "1", "--out", str(out)]
    assert optimize_main(args) == 2
    err = capsys.readouterr().err.strip()
    assert err == (
        f"magic optimize: error: policy {str(missing)!r} does not exist; pass a PRISM run folder "
        "or checkpoint file (the --out of magic train)"
    )
    assert not out.exists()


def test_study_whose_trials_all_fail_exits_nonzero(tmp_path, capsys):
    """A policy folder without a checkpoint fails every trial: exit 2 with the first error."""
    policy = tmp_path / "policy"
    policy.mkdir()
    args = ["--policy", str(policy), "--budget", "2", "--episodes", "1", "--eval.image-size", "24"]
    assert optimize_main([*args, "--top-k", "1", "--out", str(tmp_path / "search")]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err.startswith("magic optimize: error: all 2 trial(s) of study 'magic' failed; ")
    assert f"trial 0 raised prism.errors.CheckpointError: no checkpoint at '{policy}" in err


def test_storage_in_a_missing_folder_is_one_line(tmp_path, capsys):
    """--storage sqlite in a missing folder exits 2 naming the URL and what to do."""
    url = f"sqlite:///{tmp_path}/missing/x.db"
    args = ["--objective", "expert", "--storage", url, "--budget", "1", "--out", str(tmp_path)]
    assert optimize_main(args) == 2
    assert capsys.readouterr().err.strip() == (
        f"magic optimize: error: storage {url!r}: the folder '{tmp_path}/missing' of its "
        "database file does not exist; create it or choose another path"
    )


def test_run_prints_a_stage_error_as_one_line(tmp_path, capsys):
    """magic run whose collection fails exits 2 with the collection's message, no traceback."""
    args = ["--collect.max-attempts", "1", "--collect.unit-size", "1", "--collect.workers", "1"]
    assert run_main(["--out", str(tmp_path), *args, "--collect.image-size", "16"]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]  # after the progress bar
    assert err == "magic run: error: collect reach ended with 1 episodes"


def test_run_prints_a_config_error_as_one_line(tmp_path, capsys):
    """A bad --config is a RunError (an OptimizeError) that magic run prints as one line with
    status 2; a bad field is tyro's parse error, also status 2; the library raises, never exits."""
    from optimize.app.config import RunConfig, RunError
    from optimize.errors import OptimizeError

    assert run_main(["--config", str(tmp_path / "nope.json")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("magic run: error: --config ") and "nope.json" in err
    with pytest.raises(SystemExit) as parsed:  # a bad field: tyro's parse error, status 2
        run_main(["--out", str(tmp_path), "--perturb.frames", "-1"])
    assert parsed.value.code == 2
    assert "frames must be >= 0 and workers >= 1, got frames=-1" in capsys.readouterr().err
    with pytest.raises(SystemExit):  # a stage's bad value: the stage's own message
        run_main(["--out", str(tmp_path), "--collect.morph", "bogus"])
    assert "--morph 'bogus' is not 'random', 'human' or JSON" in capsys.readouterr().err
    with pytest.raises(OptimizeError, match="tasks non-empty"):
        RunConfig(tasks=())
    with pytest.raises(RunError, match=r"perturb_tasks \['lift'\] must be"):
        RunConfig(perturb_tasks=("lift",))
    assert issubclass(RunError, OptimizeError)
