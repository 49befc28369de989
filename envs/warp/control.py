"""Batched end-effector control: one differential-IK step for every world at once.

The C backend's :class:`~morphgym.controller.IKController` solves mink's QP per world: an ee frame
task (position cost 1, orientation cost 0.5, Levenberg-Marquardt damping 1e-2), a posture task
(the roll joints towards 0, elbow flex towards 1 rad, wrist pitch towards 0), damping 1e-3, under
joint limits, joint speed limits and collision avoidance against the table, the cabinets and the
robot's body. :class:`BatchedIK` solves the same objective with the same costs as a box-constrained
least-squares problem per world (the joint and speed limits are boxes on Δq), by a primal-dual
active-set iteration vectorised over worlds. What differs from mink: **no collision-avoidance
constraint** (the arm may touch an obstacle that mink keeps 4 mm away; the physics still stops it),
and the orientation error is taken in the world frame (mink's in the ee frame: the same norm, so
the same solution for this isotropic cost). ``docs/warp.md`` has the measured difference.

The anchor is as in the C controller: the pose of the commanded arm configuration (``q_cmd``, the
servos' targets), and the action's displacement and rotation are the task error itself.
"""

from __future__ import annotations

import numpy as np

from morphgym import constants as C
from morphgym.controller import MAX_LEAD

POSITION_COST = 1.0
ORIENTATION_COST = 0.5
LM_DAMPING = 1e-2
DAMPING = 1e-3  # mink.solve_ik's damping
LIMIT_GAIN = 0.95  # mink.ConfigurationLimit's gain
ROLL_JOINTS = tuple(i for i, n in enumerate(C.ARM_JOINT_NAMES) if n.endswith("roll"))
#: Posture costs and targets per arm joint (as IKController's posture task).
POSTURE_COST = np.array(
    [2e-2 if i in ROLL_JOINTS else (5e-3 if i in (3, 5) else 1e-3) for i in range(7)]
)
_POSTURE_TARGET = {**dict.fromkeys(ROLL_JOINTS, 0.0), 3: 1.0, 5: 0.0}
_ACTIVE_SET_ITERATIONS = 8


def quat_to_rotvec(q: np.ndarray) -> np.ndarray:
    """(..., 4) unit quaternions wxyz → (..., 3) rotation vectors [rad]."""
    q = np.where(q[..., :1] < 0, -q, q)
    v = q[..., 1:]
    s = np.linalg.norm(v, axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(s, q[..., :1])
    scale = np.where(s > 1e-12, angle / np.maximum(s, 1e-12), 2.0)
    return v * scale


def box_qp(h: np.ndarray, g: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """argmin ½xᵀHx + gᵀx s.t. lo ≤ x ≤ hi, for a batch: H (B, n, n) positive definite, g, lo, hi
    (B, n). Primal-dual active set: solve with the active bounds fixed, add violated bounds, drop
    bounds whose multiplier has the wrong sign; converges in a few iterations for n = 7."""
    b, n = g.shape
    eye = np.broadcast_to(np.eye(n), (b, n, n))
    at_lo = np.zeros((b, n), dtype=bool)
    at_hi = np.zeros((b, n), dtype=bool)
    x = np.zeros((b, n))
    for _ in range(_ACTIVE_SET_ITERATIONS):
        active = at_lo | at_hi
        system = np.where(active[:, :, None], eye, h)
        rhs = np.where(at_lo, lo, np.where(at_hi, hi, -g))
        x = np.linalg.solve(system, rhs[..., None])[..., 0]
        grad = np.einsum("bij,bj->bi", h, x) + g  # the multiplier of an active bound, signed
        new_lo = (~active & (x < lo)) | (at_lo & (grad >= 0))
        new_hi = (~active & (x > hi)) | (at_hi & (grad <= 0))
        if np.array_equal(new_lo, at_lo) and np.array_equal(new_hi, at_hi):
            break
        at_lo, at_hi = new_lo, new_hi
    return np.clip(x, lo, hi)


class BatchedIK:
    """One IK step per world from the commanded configuration's kinematics.

    Args:
        lower, upper: (7,) arm joint limits [rad] (the same for every design).
        dt: control period [s]; joint speeds are limited to ``ARM_MAX_VELOCITY`` over it.
    """

    def __init__(self, lower: np.ndarray, upper: np.ndarray, dt: float = 1.0 / C.CONTROL_HZ):
        self.lower = np.asarray(lower, dtype=np.float64)
        self.upper = np.asarray(upper, dtype=np.float64)
        self.max_step = C.ARM_MAX_VELOCITY * dt  # [rad]

    def step(
        self,
        q_cmd: np.ndarray,
        measured: np.ndarray,
        ee_pos: np.ndarray,
        anchors: np.ndarray,
        axes: np.ndarray,
        dpos: np.ndarray,
        drot: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray]:
        """The next commanded arm joints for every world.

        Args:
            q_cmd: (N, 7) commanded arm joints [rad] (the anchor).
            measured: (N, 7) measured arm joints [rad] (the command leads them by ≤ MAX_LEAD).
            ee_pos: (N, 3) ee position in the commanded configuration [m].
            anchors, axes: (N, 7, 3) the arm joints' world anchors [m] and unit axes there.
            dpos: (N, 3) world-frame ee displacement [m].
            drot: (N, 4) unit quaternions wxyz, the world-frame ee rotation.

        Returns:
            ``(q_next, q_solution)``: (N, 7) the new command (within MAX_LEAD of ``measured`` and
            the limits) and the IK's own solution before the lead bound.
        """
        jp = np.cross(axes, (ee_pos[:, None, :] - anchors))  # (N, 7, 3): column j is axis × r
        jac = np.concatenate([jp, axes], axis=2).transpose(0, 2, 1)  # (N, 6, 7)
        err = np.concatenate([dpos, quat_to_rotvec(drot)], axis=1)  # (N, 6)
        w = np.array([POSITION_COST] * 3 + [ORIENTATION_COST] * 3)
        wj, we = jac * w[None, :, None], err * w
        h = np.einsum("bki,bkj->bij", wj, wj)
        g = -np.einsum("bki,bk->bi", wj, we)
        lm = LM_DAMPING * np.einsum("bk,bk->b", we, we)
        target = q_cmd.copy()
        for j, value in _POSTURE_TARGET.items():
            target[:, j] = value
        pw2 = POSTURE_COST**2
        h = h + np.eye(7) * (pw2 + DAMPING)[None] + lm[:, None, None] * np.eye(7)
        g = g - pw2 * (target - q_cmd)
        lo = np.maximum(-self.max_step, LIMIT_GAIN * (self.lower - q_cmd))
        hi = np.minimum(self.max_step, LIMIT_GAIN * (self.upper - q_cmd))
        hi = np.maximum(hi, lo)
        solution = q_cmd + box_qp(h, g, lo, hi)
        q = np.clip(solution, measured - MAX_LEAD, measured + MAX_LEAD)
        return np.clip(q, self.lower, self.upper), solution
