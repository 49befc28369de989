"""Exceptions raised by `prism`.

Every error the package raises derives from `PrismError`; those about a bad value (a config field, a
file's contents, an observation) also derive from `ValueError`, so callers can catch either.
"""

from __future__ import annotations


class PrismError(Exception):
    """Base class of every error raised by `prism`."""


class ConfigError(PrismError, ValueError):
    """A configuration field has a bad value, or a run folder does not match the config."""


class DatasetError(PrismError, ValueError):
    """A dataset folder or HDF5 file does not follow `docs/dataset.md`."""


class CheckpointError(PrismError, ValueError):
    """A checkpoint file is truncated, foreign or does not match the model."""


class ObservationError(PrismError, ValueError):
    """An observation passed to `Policy.act` is missing a key or has the wrong shape."""


class ShapeError(PrismError, ValueError):
    """A tensor passed to a `prism` function has the wrong shape."""
