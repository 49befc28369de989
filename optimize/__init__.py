"""optimize: the surrogate evaluator, the morphology search and its report (joins morphgym and prism).

This package is the search library; the application built on it lives in two subpackages:
``optimize.app`` (the ``magic`` command, the pipeline ``magic run``, its configs and presets,
DAgger) and ``optimize.experiments`` (the paper's experiments A–D that ``examples/`` run).

The public names load on first use, so that ``import optimize`` (and the ``magic`` command) stays
cheap: the search imports Optuna and MuJoCo, the report matplotlib, and none of them torch until a
policy is loaded. Submodules are modules: ``optimize.evaluate.evaluate(...)`` and
``optimize.search.search(cfg)`` are the entry functions (``from optimize.search import search``).

What lives here:

- ``evaluate``: the surrogate: a policy's (or the expert's) success rate on one design.
- ``pruning``: multi-fidelity evaluation: rungs of paired episodes for Optuna's pruners.
- ``search``: the morphology search (``magic optimize``): Optuna over the seven link deltas.
- ``vizier_sampler``: an Optuna sampler backed by OSS Vizier (the extra ``morphgym[vizier]``).
- ``report``: ``magic report``: a search's best designs against the human design, as a folder.
- ``errors``: ``OptimizeError``, base of each module's error (``SearchError``, ``ReportError``, …).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from optimize.errors import OptimizeError, SearchError
    from optimize.evaluate import (
        HELD_OUT_SEED,
        PAPER_EPISODES,
        EvalConfig,
        EvalResult,
        EvaluationError,
        wilson_interval,
    )
    from optimize.report import ReportConfig, ReportError, write_report
    from optimize.search import SearchConfig

#: public name -> the submodule that defines it
_EXPORTS: dict[str, str] = {
    "HELD_OUT_SEED": "optimize.evaluate",
    "PAPER_EPISODES": "optimize.evaluate",
    "EvalConfig": "optimize.evaluate",
    "EvalResult": "optimize.evaluate",
    "EvaluationError": "optimize.evaluate",
    "wilson_interval": "optimize.evaluate",
    "SearchConfig": "optimize.search",
    "SearchError": "optimize.errors",
    "ReportConfig": "optimize.report",
    "ReportError": "optimize.report",
    "write_report": "optimize.report",
    "OptimizeError": "optimize.errors",
}

__all__ = [
    "HELD_OUT_SEED",
    "PAPER_EPISODES",
    "EvalConfig",
    "EvalResult",
    "EvaluationError",
    "OptimizeError",
    "ReportConfig",
    "ReportError",
    "SearchConfig",
    "SearchError",
    "wilson_interval",
    "write_report",
]


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        value = getattr(importlib.import_module(_EXPORTS[name]), name)
        globals()[name] = value
        return value
    try:  # a submodule not imported yet: optimize.search, optimize.app, ...
        return importlib.import_module(f"{__name__}.{name}")
    except ModuleNotFoundError as exc:
        if exc.name != f"{__name__}.{name}":  # the submodule exists; something it imports not
            raise
        raise AttributeError(f"module 'optimize' has no attribute {name!r}") from None


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
