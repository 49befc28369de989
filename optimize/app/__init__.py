"""optimize.app: the application on top of the search library: the ``magic`` command and the
pipeline it runs.

- ``cli``: the ``magic`` command, which dispatches to the subcommand of each stage.
- ``config``: ``magic run``'s :class:`RunConfig`, which holds each stage's own config.
- ``presets``: the run configs of every scale (``--config tiny|quick|small|medium|paper|…``).
- ``pipeline``: ``magic run``: collection → PRISM → search → report, each stage resumable.
- ``dagger``: ``magic dagger``: roll out a policy, relabel with the expert, retrain.

``from optimize.app import RunConfig, PRESETS, run`` gives the names a notebook needs; they load on
first use, so that ``magic --help`` stays fast.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from optimize.app.config import RunConfig, RunError
    from optimize.app.dagger import DaggerConfig, DaggerError
    from optimize.app.pipeline import run
    from optimize.app.presets import PRESETS

_EXPORTS: dict[str, str] = {
    "RunConfig": "optimize.app.config",
    "RunError": "optimize.app.config",
    "PRESETS": "optimize.app.presets",
    "run": "optimize.app.pipeline",
    "DaggerConfig": "optimize.app.dagger",
    "DaggerError": "optimize.app.dagger",
}

__all__ = [
    "PRESETS",
    "DaggerConfig",
    "DaggerError",
    "RunConfig",
    "RunError",
    "run",
]


def __getattr__(name: str) -> Any:
    if name not in _EXPORTS:
        raise AttributeError(f"module 'optimize.app' has no attribute {name!r}")
    value = getattr(importlib.import_module(_EXPORTS[name]), name)
    globals()[name] = value
    return value
