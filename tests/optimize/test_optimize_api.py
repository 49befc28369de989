"""The public names of optimize: loaded on first use; submodules are modules."""

import subprocess
import sys

import optimize


def test_every_public_name_resolves():
    """Each name in optimize.__all__ is an attribute of the package."""
    assert {"EvalConfig", "SearchConfig", "write_report", "wilson_interval"} <= set(
        optimize.__all__
    )
    assert [n for n in optimize.__all__ if not hasattr(optimize, n)] == []


def test_import_loads_no_heavy_module():
    """``import optimize`` loads neither torch nor Optuna, MuJoCo or matplotlib."""
    code = (
        "import sys, optimize; "
        "print([m for m in ('torch', 'optuna', 'mujoco', 'matplotlib') if m in sys.modules])"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout


def test_submodules_are_modules():
    """``import optimize.search as m`` gives the module, before and after the package's names load."""
    code = (
        "import types, optimize; optimize.SearchConfig; import optimize.search as m; "
        "import optimize.evaluate as e; "
        "print(isinstance(m, types.ModuleType), isinstance(optimize.evaluate, types.ModuleType), "
        "callable(m.search), callable(e.evaluate))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "True True True True", out.stdout


def test_evaluate_scores_the_expert():
    """optimize.evaluate.evaluate scores the expert on the human design: it solves every reach episode."""
    from optimize.evaluate import evaluate

    result = evaluate(None, None, "reach", 2, optimize.HELD_OUT_SEED, mode="expert", image_size=24)
    assert result.seeds == (optimize.HELD_OUT_SEED, optimize.HELD_OUT_SEED + 1)
    assert isinstance(result, optimize.EvalResult) and result.success_rate == 1.0
