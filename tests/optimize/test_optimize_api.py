"""The public names of optimize: loaded on first use, functions ahead of their submodules."""

import subprocess
import sys

import optimize


def test_every_public_name_resolves():
    """Each name in optimize.__all__ is an attribute of the package; the entry points are there."""
    entry_points = {"evaluate", "search", "write_report", "dagger", "run", "wilson_interval"}
    assert entry_points <= set(optimize.__all__)
    assert [name for name in optimize.__all__ if not hasattr(optimize, name)] == []


def test_import_loads_no_heavy_module():
    """``import optimize`` loads neither torch nor Optuna, MuJoCo or matplotlib."""
    code = (
        "import sys, optimize; "
        "print([m for m in ('torch', 'optuna', 'mujoco', 'matplotlib') if m in sys.modules])"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout


def test_functions_are_not_hidden_by_their_submodules():
    """After ``import optimize.search`` (and so optimize.evaluate), the names are still functions."""
    code = (
        "import optimize.search, optimize.run, optimize.dagger; import optimize; "
        "print([callable(getattr(optimize, n)) for n in ('evaluate', 'search', 'run', 'dagger')])"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[True, True, True, True]", out.stdout


def test_evaluate_at_package_level():
    """optimize.evaluate scores the expert on the human design: it solves every reach episode."""
    result = optimize.evaluate(
        None, None, "reach", 2, optimize.HELD_OUT_SEED, mode="expert", image_size=24
    )
    assert result.seeds == (optimize.HELD_OUT_SEED, optimize.HELD_OUT_SEED + 1)
    assert isinstance(result, optimize.EvalResult) and result.success_rate == 1.0
