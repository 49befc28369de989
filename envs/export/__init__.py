"""``magic export``: a morphgym dataset folder in another library's format, without that library
where it cannot be installed here.

What lives here: ``config`` (the command's settings), ``folders`` (the source's check, the atomic
output), ``lerobot`` (LeRobot's dataset format v3.0, written with pyarrow, pandas and PyAV;
``lerobot_files``: its parquet and mp4 files; ``stats``: its feature statistics) and ``minari`` (a
Minari dataset through Minari's own writer). The formats' packages (the ``export`` extra) load only
when an export runs. The feature mapping and how to train on an export: docs/dataset.md, "Export
to LeRobot and Minari".
"""

from __future__ import annotations

import sys
from pathlib import Path

import tyro

from morphgym.errors import ExportError
from morphgym.export.config import ExportConfig


def export(cfg: ExportConfig) -> Path:
    """Runs the export ``cfg`` asks for; returns the folder written."""
    if cfg.format == "lerobot":
        from morphgym.export.lerobot import export_lerobot

        assert cfg.out is not None  # ExportConfig requires it for lerobot
        return export_lerobot(cfg.data, cfg.out, video=cfg.video, overwrite=cfg.overwrite)
    from morphgym.export.minari import export_minari

    assert cfg.name is not None  # ExportConfig requires it for minari
    return export_minari(cfg.data, cfg.name, data_format=cfg.minari_format, overwrite=cfg.overwrite)


def main(argv: list[str] | None = None) -> int:
    """``magic export``: 0 when written; 2 with one line naming what is wrong when refused."""
    try:
        cfg = tyro.cli(ExportConfig, args=argv, prog="magic export")
        print(f"export: {cfg.format} dataset in {export(cfg)}")
    except ExportError as error:
        print(f"magic export: error: {error}", file=sys.stderr)
        return 2
    return 0


__all__ = ["ExportConfig", "export", "main"]
