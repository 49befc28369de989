"""The MuJoCo Warp backend: many worlds of one task in one batch, every world its own design.

Needs the ``warp`` extra (``pip install 'morphgym[warp]'``: ``mujoco-warp`` and ``warp-lang``);
``import morphgym`` never imports it. :class:`BatchedMorphEnv` is the batched env,
:class:`BatchedExpert` the scripted experts of its worlds, :class:`DesignBatch` the model of many
designs (docs/warp.md).
"""

from __future__ import annotations

from morphgym.warp.env import RENDERER, BatchedMorphEnv
from morphgym.warp.model import DesignBatch, build_warp_model, design_fields

__all__ = ["RENDERER", "BatchedMorphEnv", "DesignBatch", "build_warp_model", "design_fields"]
