"""Nested configs' command-line flags and the flat names they had before the nesting (issue 16).

A field of a nested config (``RunConfig.search.budget``, ``SearchConfig.eval.workers``) keeps its
flat name of before as a tyro alias (``--budget`` beside ``--search.budget``) and as a key a flat
dict may use: a JSON config file of ``magic run``, the stored config of an older study.
:func:`split_fields` sorts such a dict, flat or nested, into the values of each level.
"""

from __future__ import annotations

import dataclasses
import typing
from collections.abc import Iterable, Mapping
from typing import Any

import tyro


def flag(help: str, flat: str | None = None) -> Any:
    """tyro's field options; ``flat`` is the field's name before the nesting, kept as a
    command-line alias (``--train-steps``) and a key of a flat dict (:func:`split_fields`)."""
    return tyro.conf.arg(help=help, aliases=(f"--{flat.replace('_', '-')}",) if flat else None)


def flat_names(nested: Mapping[str, type]) -> dict[str, tuple[str, str]]:
    """Each flat name (a field's alias without ``--``) of the configs ``nested`` (field → its
    config class) → (the nested field, the field of its config)."""
    names = {}
    for outer, settings in nested.items():
        for name, hint in typing.get_type_hints(settings, include_extras=True).items():
            for option in getattr(hint, "__metadata__", ()):
                for alias in getattr(option, "aliases", None) or ():
                    names[alias.removeprefix("--").replace("-", "_")] = (outer, name)
    return names


def split_fields(
    fields: Mapping[str, Any], top: Iterable[str], nested: Mapping[str, type]
) -> tuple[dict[str, Any], dict[str, dict[str, Any]], list[str]]:
    """Sorts ``fields`` into the top-level values (names in ``top``) and, per nested field of
    ``nested``, its config's values, given as a dict under the nested field's name
    (``{"search": {"budget": 30}}``) or by their flat names (``{"budget": 30}``).

    Returns:
        the top-level values, the nested ones by nested field, and the names that are none of
        these (``search.budgett`` for a bad name inside a nested dict), which are left out.
    """
    top, flat = set(top), flat_names(nested)
    direct: dict[str, Any] = {}
    inner: dict[str, dict[str, Any]] = {}
    unknown: list[str] = []
    for key, value in fields.items():
        if key in nested and isinstance(value, dict):
            known = {f.name for f in dataclasses.fields(nested[key])}
            unknown += [f"{key}.{name}" for name in value if name not in known]
            inner.setdefault(key, {}).update({k: v for k, v in value.items() if k in known})
        elif key in top:
            direct[key] = value
        elif key in flat:
            outer, name = flat[key]
            inner.setdefault(outer, {})[name] = value
        else:
            unknown.append(key)
    return direct, inner, unknown
