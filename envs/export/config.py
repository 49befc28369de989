"""``magic export``'s settings: which format, from which dataset folder, to where."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Annotated, Literal

import tyro

from morphgym.errors import ExportError

#: The formats ``magic export`` writes.
FORMATS = ("lerobot", "minari")
#: ``--video``: none (PNG frames in the parquet, lossless) or the codec of an mp4 per file.
VIDEOS = ("none", "av1", "h264")


@dataclasses.dataclass(frozen=True)
class ExportConfig:
    """Export a morphgym dataset folder as a LeRobot dataset (v3.0) or a Minari dataset."""

    format: Annotated[
        Literal["lerobot", "minari"], tyro.conf.arg(help="lerobot (a folder, --out) or minari")
    ]
    data: Annotated[Path, tyro.conf.arg(help="the morphgym dataset folder (shard-*.hdf5)")]
    out: Annotated[Path | None, tyro.conf.arg(help="lerobot: the dataset folder to write")] = None
    name: Annotated[
        str | None,
        tyro.conf.arg(
            help="minari: the dataset id, e.g. morphgym/reach-v0, written under "
            "MINARI_DATASETS_PATH (default ~/.minari/datasets)"
        ),
    ] = None
    video: Annotated[
        Literal["none", "av1", "h264"],
        tyro.conf.arg(
            help="lerobot: images as PNG in the parquet (none: lossless, no decoder needed) or "
            "an mp4 video of this codec (lossy, smaller)"
        ),
    ] = "none"
    minari_format: Annotated[
        Literal["hdf5", "arrow"], tyro.conf.arg(help="minari: its storage format")
    ] = "hdf5"
    overwrite: Annotated[bool, tyro.conf.arg(help="replace an earlier export of that name")] = False

    def __post_init__(self) -> None:
        object.__setattr__(self, "data", Path(self.data))  # a str from Python callers, too
        if self.format not in FORMATS:
            raise ExportError(f"unknown format {self.format!r}; valid formats are {list(FORMATS)}")
        if self.video not in VIDEOS:
            raise ExportError(f"unknown video {self.video!r}; valid choices are {list(VIDEOS)}")
        if self.format == "lerobot" and self.out is None:
            raise ExportError("--format lerobot writes a folder: pass --out DIR")
        if self.format == "minari" and not self.name:
            raise ExportError("--format minari writes a named dataset: pass --name NAME")
        if self.format == "minari" and self.video != "none":
            raise ExportError(f"--video {self.video} is LeRobot's; Minari stores raw frames")
