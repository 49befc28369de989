"""Shared test setup: headless rendering and a small thread budget."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
