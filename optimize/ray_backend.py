"""Runs a function over argument tuples as Ray tasks: the evaluator's ``backend="ray"``.

Ray is imported here, only when a Ray backend is asked for, so the rest of ``optimize`` works
without it. ``ray.init()`` joins the cluster named by ``RAY_ADDRESS`` (or one started with
``ray start`` on this machine) and otherwise starts a local Ray with one worker per CPU.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, TypeVar

R = TypeVar("R")


def map_tasks(
    fn: Callable[..., R], calls: Sequence[tuple[Any, ...]], num_cpus: float = 1
) -> list[R]:
    """``[fn(*call) for call in calls]``, each call one Ray task of ``num_cpus`` CPUs, in order.

    Args:
        fn: a module-level function (workers import it by name).
        calls: the positional arguments of each call.
        num_cpus: CPUs Ray reserves per task; 1 keeps one env stepper per core.
    """
    try:
        import ray
    except ImportError as exc:
        raise ImportError(
            "backend 'ray' needs Ray: pip install 'ray>=2.30' (or use backend 'process')"
        ) from exc
    if not ray.is_initialized():
        ray.init(include_dashboard=False, log_to_driver=False)
    remote = ray.remote(num_cpus=num_cpus)(fn)
    return ray.get([remote.remote(*call) for call in calls])
