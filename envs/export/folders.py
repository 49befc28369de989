"""The folders an export reads and writes: the source dataset's check (its shards and the names of
its design vector), and the staging folder that makes an export atomic."""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import h5py

from morphgym.constants import LINKS
from morphgym.dataset import SHARD_PREFIX, SHARD_SUFFIX, read_shard_attrs, shard_paths
from morphgym.errors import ExportError
from morphgym.morphology import DESIGN_VARIABLES
from morphgym.schema import FORMAT, READ_VERSIONS


def source_shards(folder: Path, versions: tuple[int, ...] = READ_VERSIONS) -> list[dict[str, Any]]:
    """The root attributes of every shard of the dataset folder ``folder``, in unit order.

    Raises:
        ExportError: ``folder`` is no folder or holds no shard, a shard is of another format, of a
            ``format_version`` not in ``versions``, names other design variables than the links
            (and the camera mount's), or the shards disagree on the image size or on the width of
            the design (``morph``: 7 links, or 10 with the camera mount).
    """
    if not Path(folder).is_dir():
        raise ExportError(f"--data {str(folder)!r} is not a folder")
    paths = shard_paths(folder)
    if not paths:
        raise ExportError(
            f"no {SHARD_PREFIX}*{SHARD_SUFFIX} shard in {str(folder)!r}: --data takes a folder "
            "written by magic collect (or dagger, perturb)"
        )
    shards: list[dict[str, Any]] = []
    for path in paths:
        attrs = read_shard_attrs(path)
        if attrs.get("format") != FORMAT:
            raise ExportError(f"{path}: format {attrs.get('format')!r} is not {FORMAT!r}")
        if attrs.get("format_version") not in versions:
            raise ExportError(
                f"{path}: format_version {attrs.get('format_version')!r}; this export reads "
                f"{' or '.join(map(str, versions))} (docs/dataset.md, version history)"
            )
        names = design_names(attrs)
        if names not in (LINKS, DESIGN_VARIABLES):
            raise ExportError(
                f"{path}: design_variables {list(names)} are neither the links {list(LINKS)} nor "
                f"the links and the camera mount {list(DESIGN_VARIABLES)}"
            )
        if shards and names != design_names(shards[0]):
            raise ExportError(
                f"{path}: a design of {len(names)} entries where {paths[0].name} has "
                f"{len(design_names(shards[0]))}; an export holds designs of one kind (the links, "
                "or the links and the camera mount): export these folders apart"
            )
        shards.append(attrs)
    sizes = sorted({int(a["image_size"]) for a in shards})
    if len(sizes) > 1:
        raise ExportError(f"the shards of {str(folder)!r} disagree on image_size: {sizes}")
    return shards


def design_names(attrs: dict[str, Any]) -> tuple[str, ...]:
    """The names of a shard's ``morph`` columns (its root attributes ``attrs``): its
    ``design_variables``, the seven links where it has none (shards from before 2026-12-21)."""
    return tuple(attrs.get("design_variables", LINKS))


def check_design(group: h5py.Group, names: tuple[str, ...]) -> None:
    """Checks that the episode ``group`` holds a design of the width ``names`` say.

    Raises:
        ExportError: its ``obs/morph`` or its ``morph`` attribute has another width.
    """
    widths = {int(group["obs/morph"].shape[-1]), len(group.attrs["morph"])}
    if widths != {len(names)}:
        raise ExportError(
            f"{group.file.filename}:{group.name}: a design of {max(widths - {len(names)})} entries "
            f"where its shard's design_variables name {len(names)}"
        )


@contextlib.contextmanager
def staged(
    out: Path, finished: Callable[[Path], bool], overwrite: bool, hidden: bool = False
) -> Iterator[Path]:
    """A fresh folder beside ``out`` to write into; it becomes ``out`` when the block ends, and is
    removed when the block raises. A killed export leaves only ``<out>.tmp-…`` (``.<out>.tmp-…``
    with ``hidden``, where a reader lists the folders beside it).

    Args:
        out: the folder the export makes.
        finished: whether a folder holds a complete export of this format (``overwrite`` replaces
            only such a folder, never an unrelated one).
        overwrite: replace a finished ``out``.
        hidden: name the staging folder with a leading dot.

    Raises:
        ExportError: ``out`` is a finished export and not ``overwrite``, or holds something else.
    """
    out = Path(out)
    if out.exists():
        if not finished(out) and (not out.is_dir() or any(out.iterdir())):
            raise ExportError(f"{out} exists and is no finished export: not touching it")
        if finished(out) and not overwrite:
            raise ExportError(f"{out} holds a finished export; pass --overwrite to replace it")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f"{'.' if hidden else ''}{out.name}.tmp-", dir=out.parent))
    try:
        yield tmp
        old = out.with_name(tmp.name + "-old")
        if out.exists():
            os.replace(out, old)  # out is briefly absent, never half written
        os.replace(tmp, out)
        shutil.rmtree(old, ignore_errors=True)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
