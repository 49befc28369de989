"""optimize: the surrogate evaluator, the morphology search and its report (joins morphgym and prism).

The public names load on first use, so that ``import optimize`` (and the ``magic`` command, which
lives here) stays cheap: the search imports Optuna and MuJoCo, the report matplotlib, and none of them
torch until a policy is loaded.

``evaluate``, ``search``, ``dagger`` and ``run`` are both functions and submodules; here they are the
functions (``optimize.search(cfg)``). For the module, write ``from optimize.search import ...`` or
``importlib.import_module("optimize.search")``: ``import optimize.search as m`` gives the function.

What lives here:

- ``evaluate``: the surrogate: a policy's (or the expert's) success rate on one design.
- ``pruning``: multi-fidelity evaluation: rungs of paired episodes for Optuna's pruners.
- ``search``: the morphology search (``magic optimize``): Optuna over the seven link deltas.
- ``vizier_sampler``: an Optuna sampler backed by OSS Vizier (the extra ``morphgym[vizier]``).
- ``ray_backend``: the evaluator's ``backend="ray"``: a function over argument tuples as Ray tasks.
- ``report``: ``magic report``: a search's best designs against the human design, as a folder.
- ``dagger``: DAgger rounds (``magic dagger``): roll out a policy, relabel with the expert, retrain.
- ``run_config``: ``magic run``'s ``RunConfig`` of four stage settings, and its presets.
- ``run``: ``magic run``: the whole pipeline, collection → PRISM → search → report.
- ``experiments``: the paper's experiments A–D, as functions the scripts under ``examples/`` call.
- ``flags``: nested configs' command-line flags and the flat names they had before the nesting.
- ``cli``: the ``magic`` command, which dispatches to the subcommand of each stage.
- ``errors``: ``OptimizeError``, base of each module's error (``SearchError``, ``RunError``, …).
"""

from __future__ import annotations

import importlib
import sys
import types
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from optimize.dagger import DaggerConfig, DaggerError, dagger
    from optimize.errors import OptimizeError
    from optimize.evaluate import (
        HELD_OUT_SEED,
        PAPER_EPISODES,
        EvalConfig,
        EvalResult,
        EvaluationError,
        evaluate,
        wilson_interval,
    )
    from optimize.report import ReportConfig, ReportError, write_report
    from optimize.run import RunConfig, RunError, run
    from optimize.search import SearchConfig, SearchError, search

#: public name -> the submodule that defines it
_EXPORTS: dict[str, str] = {
    "HELD_OUT_SEED": "optimize.evaluate",
    "PAPER_EPISODES": "optimize.evaluate",
    "EvalConfig": "optimize.evaluate",
    "EvalResult": "optimize.evaluate",
    "EvaluationError": "optimize.evaluate",
    "evaluate": "optimize.evaluate",
    "wilson_interval": "optimize.evaluate",
    "SearchConfig": "optimize.search",
    "SearchError": "optimize.search",
    "search": "optimize.search",
    "ReportConfig": "optimize.report",
    "ReportError": "optimize.report",
    "write_report": "optimize.report",
    "DaggerConfig": "optimize.dagger",
    "DaggerError": "optimize.dagger",
    "dagger": "optimize.dagger",
    "RunConfig": "optimize.run",
    "RunError": "optimize.run",
    "run": "optimize.run",
    "OptimizeError": "optimize.errors",
}

__all__ = [
    "HELD_OUT_SEED",
    "PAPER_EPISODES",
    "DaggerConfig",
    "DaggerError",
    "EvalConfig",
    "EvalResult",
    "EvaluationError",
    "OptimizeError",
    "ReportConfig",
    "ReportError",
    "RunConfig",
    "RunError",
    "SearchConfig",
    "SearchError",
    "dagger",
    "evaluate",
    "run",
    "search",
    "wilson_interval",
    "write_report",
]


def __getattr__(name: str) -> Any:
    if name not in _EXPORTS:
        raise AttributeError(f"module 'optimize' has no attribute {name!r}")
    value = getattr(importlib.import_module(_EXPORTS[name]), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))


class _Package(types.ModuleType):
    """This package's module type: importing a submodule never hides the function it is named after.

    Python binds each imported submodule as an attribute of its package, so once anything imported
    ``optimize.search``, ``optimize.search`` would be that module instead of the function.
    """

    def __setattr__(self, name: str, value: Any) -> None:
        if isinstance(value, types.ModuleType) and name in _EXPORTS:
            return
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package
