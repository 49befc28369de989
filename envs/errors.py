"""Exceptions of morphgym: one base, and subclasses that are also the built-in type a caller expects."""

from __future__ import annotations


class MorphgymError(Exception):
    """Base of every error raised by morphgym."""


class MorphologyError(MorphgymError, ValueError):
    """A morphology value is out of range, of the wrong length, non-finite or names an unknown link."""


class EnvConfigError(MorphgymError, ValueError):
    """A bad environment argument (task name, image size, morphology mode)."""


class ActionError(MorphgymError, ValueError):
    """An action of the wrong shape or with NaN/inf entries."""


class ExportError(MorphgymError, ValueError):
    """An export refused: no dataset to read, a format it cannot hold, or an output in the way."""
