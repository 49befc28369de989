"""Rendering: an offscreen camera renderer that keeps its GL context when the model changes, and the
overview | onboard picture that the demo, the inspection sheet, the collection and report videos share.

``mujoco.Renderer`` creates a new GL context per model; on llvmpipe that costs ~150 ms (context set-up
and shader compilation on the first frame), which dominated a design switch. :class:`CameraRenderer`
creates its context once and, on :meth:`~CameraRenderer.set_model`, only rebuilds the ``MjrContext``
and ``MjvScene`` (~6 ms). The images are the same as ``mujoco.Renderer``'s (checked by
``tests/envs/test_env.py::test_onboard_image_after_a_design_switch``).

The GL context is made by the first :meth:`~CameraRenderer.render`, in the process that renders:
llvmpipe's rasteriser threads do not survive a fork but its EGL display does, so a forked child that
made a context on a display its parent had set up waited for those threads forever. That was the
hang of gymnasium's ``AsyncVectorEnv(context="fork")``, whose parent builds (and closes) one env for
its spaces without rendering. A parent that has itself rendered forks safely only without those
threads: ``import morphgym`` sets ``LP_NUM_THREADS=0`` unless the user chose (docs/robot.md).
"""

from __future__ import annotations

from typing import Literal

import mujoco
import numpy as np

FITS = ("pad", "crop")


class CameraRenderer:
    """Renders named cameras of a model at a fixed size; ``set_model`` swaps the model in place.

    Args:
        model: the first model to render.
        height: image height [px].
        width: image width [px].
    """

    MAX_GEOM = 1000  # the scene has ~50 geoms; mujoco.Renderer's 10000 costs ~15 ms to allocate

    def __init__(self, model: mujoco.MjModel, height: int, width: int) -> None:
        self._rect = mujoco.MjrRect(0, 0, width, height)
        self._pixels = np.empty((height, width, 3), dtype=np.uint8)
        self._option = mujoco.MjvOption()
        self._perturb = mujoco.MjvPerturb()
        self._camera = mujoco.MjvCamera()
        self._camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._gl: mujoco.GLContext | None = None
        self._context: mujoco.MjrContext | None = None
        self.set_model(model)

    def set_model(self, model: mujoco.MjModel) -> None:
        """Renders ``model`` from now on (a new design), keeping the GL context."""
        self._model = model
        self._scene = mujoco.MjvScene(model, maxgeom=self.MAX_GEOM)
        if self._gl is not None:  # else the first render uploads it
            self._upload_model()

    def update_scene(self, data: mujoco.MjData, camera: str) -> None:
        """Updates the scene from ``data`` as seen by the named camera."""
        self._camera.fixedcamid = self._model.camera(camera).id
        mujoco.mjv_updateScene(
            self._model,
            data,
            self._option,
            self._perturb,
            self._camera,
            mujoco.mjtCatBit.mjCAT_ALL,
            self._scene,
        )

    def render(self) -> np.ndarray:
        """The image (height, width, 3) uint8 of the last ``update_scene``."""
        gl = self._gl if self._gl is not None else self._make_gl()
        gl.make_current()
        mujoco.mjr_render(self._rect, self._scene, self._context)
        mujoco.mjr_readPixels(self._pixels, None, self._rect, self._context)
        return self._pixels[::-1].copy()  # GL rows run bottom-up

    def close(self) -> None:
        self._free_gl()

    def _make_gl(self) -> mujoco.GLContext:
        """The GL context of the first render, made in the process that renders."""
        self._gl = mujoco.GLContext(self._rect.width, self._rect.height)
        self._upload_model()
        return self._gl

    def _upload_model(self) -> None:
        """Builds the model's ``MjrContext`` (meshes, textures) in this renderer's GL context."""
        assert self._gl is not None
        self._gl.make_current()
        if self._context is not None:
            self._context.free()
        self._context = mujoco.MjrContext(self._model, mujoco.mjtFontScale.mjFONTSCALE_150)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._context)

    def _free_gl(self) -> None:
        if self._gl is None:
            return
        self._gl.make_current()
        if self._context is not None:
            self._context.free()
            self._context = None
        self._gl.free()
        self._gl = None


def side_by_side(
    overview: np.ndarray, onboard: np.ndarray, *, fit: Literal["pad", "crop"] = "pad"
) -> np.ndarray:
    """Overview | onboard image, the onboard one scaled up (nearest pixel) to the overview's height.

    The onboard image is repeated ``k = max(1, H // h)`` times along each axis, an integer factor so
    that every camera pixel stays a sharp ``k × k`` block.

    Args:
        overview: (H, W, 3) uint8.
        onboard: (h, w, 3) uint8.
        fit: how the two heights meet when ``k·h ≠ H``. ``"pad"`` keeps the overview whole: the
            onboard block sits at the top of a black (H, k·w) panel, cut to H rows if taller.
            ``"crop"`` cuts both to the shorter one's height, dropping bottom rows.

    Returns:
        (H, W + k·w, 3) uint8 with ``"pad"``; (min(H, k·h), W + k·w, 3) uint8 with ``"crop"``.
    """
    if fit not in FITS:
        raise ValueError(f"fit {fit!r} is not one of {list(FITS)}")
    if overview.ndim != 3 or onboard.ndim != 3 or overview.shape[2] != onboard.shape[2]:
        raise ValueError(
            f"need two (H, W, C) images with the same C, got {overview.shape} and {onboard.shape}"
        )
    h = overview.shape[0]
    k = max(1, h // onboard.shape[0])
    big = onboard.repeat(k, axis=0).repeat(k, axis=1)  # (k·h, k·w, 3)
    if fit == "crop":
        rows = min(h, big.shape[0])
        return np.concatenate([overview[:rows], big[:rows]], axis=1)
    panel = np.zeros((h, big.shape[1], big.shape[2]), dtype=big.dtype)
    panel[: big.shape[0]] = big[:h]
    return np.concatenate([overview, panel], axis=1)
