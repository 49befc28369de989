"""The folders an export reads and writes: the source dataset's check, and the staging folder that
makes an export atomic."""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from morphgym.dataset import SHARD_PREFIX, SHARD_SUFFIX, read_shard_attrs, shard_paths
from morphgym.errors import ExportError
from morphgym.schema import FORMAT, READ_VERSIONS


def source_shards(folder: Path, versions: tuple[int, ...] = READ_VERSIONS) -> list[dict[str, Any]]:
    """The root attributes of every shard of the dataset folder ``folder``, in unit order.

    Raises:
        ExportError: ``folder`` is no folder or holds no shard, a shard is of another format, of a
            ``format_version`` not in ``versions``, or the shards disagree on the image size.
    """
    if not Path(folder).is_dir():
        raise ExportError(f"--data {str(folder)!r} is not a folder")
    paths = shard_paths(folder)
    if not paths:
        raise ExportError(
            f"no {SHARD_PREFIX}*{SHARD_SUFFIX} shard in {str(folder)!r}: --data takes a folder "
            "written by magic collect (or dagger, perturb)"
        )
    shards = []
    for path in paths:
        attrs = read_shard_attrs(path)
        if attrs.get("format") != FORMAT:
            raise ExportError(f"{path}: format {attrs.get('format')!r} is not {FORMAT!r}")
        if attrs.get("format_version") not in versions:
            raise ExportError(
                f"{path}: format_version {attrs.get('format_version')!r}; this export reads "
                f"{' or '.join(map(str, versions))} (docs/dataset.md, version history)"
            )
        shards.append(attrs)
    sizes = sorted({int(a["image_size"]) for a in shards})
    if len(sizes) > 1:
        raise ExportError(f"the shards of {str(folder)!r} disagree on image_size: {sizes}")
    return shards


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
