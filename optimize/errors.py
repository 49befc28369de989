"""The base of every error the optimize package raises on bad input: ``except OptimizeError``."""

from __future__ import annotations


class OptimizeError(ValueError):
    """A bad argument, config or run folder given to optimize (evaluation, search, report, DAgger,
    ``magic run``). A ``ValueError``, as each of its subclasses was before it existed."""


class SearchError(OptimizeError):
    """A config, policy, sampler, pruner, storage or study the search cannot work from
    (``optimize.search`` and ``optimize.pruning``; importable from either)."""
