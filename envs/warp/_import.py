"""MuJoCo Warp and warp, imported once with a clear error when the ``warp`` extra is missing."""

from __future__ import annotations

try:
    import mujoco_warp as mjw
    import warp as wp
except ImportError as err:  # pragma: no cover - exercised only without the extra
    raise ImportError(
        "the warp backend needs MuJoCo Warp: pip install 'morphgym[warp]' "
        f"(mujoco-warp and warp-lang; import failed: {err})"
    ) from err

# Warnings only: no banner and no line per compiled kernel module in every process.
if wp.config.log_level < wp.LOG_WARNING:
    wp.config.log_level = wp.LOG_WARNING

__all__ = ["mjw", "wp"]
