"""Small rotation helpers (quaternions are wxyz, angles in radians)."""

from __future__ import annotations

import mujoco
import numpy as np

from morphgym.constants import PLACE_TILT

#: The ee pointing straight down (its approach axis x along world -z), fingers closing along world y.
QUAT_DOWN = np.array([np.sqrt(0.5), 0.0, np.sqrt(0.5), 0.0])
#: The ee pointing forward along world +x (horizontal), fingers closing along world y.
QUAT_FORWARD = np.array([1.0, 0.0, 0.0, 0.0])


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a ⊗ b (apply b, then a)."""
    out = np.zeros(4)
    mujoco.mju_mulQuat(out, np.asarray(a, float), np.asarray(b, float))
    return out


def quat_conj(q: np.ndarray) -> np.ndarray:
    return np.array([q[0], -q[1], -q[2], -q[3]])


def yaw_quat(yaw: float) -> np.ndarray:
    """Rotation about world z by ``yaw``."""
    return np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])


def down_quat(yaw: float = 0.0) -> np.ndarray:
    """The ee pointing down, turned by ``yaw`` about the vertical."""
    return quat_mul(yaw_quat(yaw), QUAT_DOWN)


def mat_to_quat(mat: np.ndarray) -> np.ndarray:
    """Rotation matrix (3, 3) or flat (9,) to a unit quaternion with w ≥ 0."""
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.asarray(mat, float).reshape(-1))
    return q if q[0] >= 0 else -q


def quat_angle(a: np.ndarray, b: np.ndarray) -> float:
    """Unsigned angle [rad] of the relative rotation between two unit quaternions."""
    d = abs(float(np.dot(a, b)))
    return 2.0 * float(np.arccos(min(1.0, d)))


def quat_to_axis_angle(q: np.ndarray) -> tuple[np.ndarray, float]:
    """Axis (3,) and angle in [0, π] of a unit quaternion."""
    q = q if q[0] >= 0 else -q
    s = float(np.linalg.norm(q[1:]))
    if s < 1e-12:
        return np.array([1.0, 0.0, 0.0]), 0.0
    return q[1:] / s, 2.0 * float(np.arctan2(s, q[0]))


def axis_angle_quat(axis: np.ndarray, angle: float) -> np.ndarray:
    axis = np.asarray(axis, float)
    return np.array([np.cos(angle / 2), *(np.sin(angle / 2) * axis)])


def shorten_rotation(q: np.ndarray, max_angle: float) -> np.ndarray:
    """The same rotation axis as unit quaternion ``q``, with its angle capped at ``max_angle``."""
    axis, angle = quat_to_axis_angle(q)
    return axis_angle_quat(axis, min(angle, max_angle))


def yaw_of_box(quat: np.ndarray) -> float:
    """Yaw of a box lying flat, folded into [-π/4, π/4] (a cube looks the same every 90°)."""
    w, x, y, z = quat
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return float((yaw + np.pi / 4) % (np.pi / 2) - np.pi / 4)


def place_quat() -> np.ndarray:
    """The ee pointing forward into a cabinet, tilted ``PLACE_TILT`` below horizontal."""
    return quat_mul(axis_angle_quat(np.array([0.0, 1.0, 0.0]), PLACE_TILT), QUAT_FORWARD)
