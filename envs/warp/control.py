"""Batched end-effector control: one differential-IK step for every world at once.

The C backend's :class:`~morphgym.controller.IKController` solves mink's QP per world: an ee frame
task (position cost 1, orientation cost 0.5, Levenberg-Marquardt damping 1e-2), a posture task
(the roll joints towards 0, elbow flex towards 1 rad, wrist pitch towards 0), damping 1e-3, under
joint limits, joint speed limits and collision avoidance against the table, the cabinets and the
robot's body. :class:`BatchedIK` solves the same QP for every world at once, term by term as mink
states it (the frame task's se(3) body-twist error and its ``jlog`` Jacobian, the posture task,
the damping), with the joint and speed limits as boxes on Δq, solved exactly by a primal active-set
method vectorised over worlds: its joint targets equal mink's to ~1e-7 rad. What it lacks is
mink's **collision-avoidance constraint** (the arm may touch an obstacle that mink keeps 4 mm away;
the physics still stops it). ``docs/warp.md`` has the measurements.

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
_ACTIVE_SET_ITERATIONS = 64  # a bound is added or dropped per iteration


def quat_to_rotvec(q: np.ndarray) -> np.ndarray:
    """(..., 4) unit quaternions wxyz → (..., 3) rotation vectors [rad]."""
    q = np.where(q[..., :1] < 0, -q, q)
    v = q[..., 1:]
    s = np.linalg.norm(v, axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(s, q[..., :1])
    scale = np.where(s > 1e-12, angle / np.maximum(s, 1e-12), 2.0)
    return v * scale


def quat_to_mat(q: np.ndarray) -> np.ndarray:
    """(N, 4) unit quaternions wxyz → (N, 3, 3) rotation matrices."""
    w, x, y, z = q.T
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=1,
    )


def _skew(v: np.ndarray) -> np.ndarray:
    """(N, 3) → (N, 3, 3) cross-product matrices."""
    z = np.zeros(len(v))
    x, y, w = v.T
    return np.stack(
        [np.stack([z, -w, y], -1), np.stack([w, z, -x], -1), np.stack([-y, x, z], -1)], axis=1
    )


def se3_error_and_map(
    ee_rot: np.ndarray, dpos: np.ndarray, drot: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """mink's ``FrameTask`` error and the map its Jacobian applies, for the target that displaces
    the ee by ``dpos`` and turns it by ``drot`` (both in the world frame), batched.

    The error is the body twist ``e = log(T_b⁻¹ T_t)`` ∈ se(3) ([v, ω], mink's order) and the
    task Jacobian is ``-ljacinv(e) · J_body``, with ``J_body`` the ee's Jacobian in its own frame
    (mink's ``jlog(T_tb) = ljacinv(log T_bt)``). Returns ``(e (N, 6), M (N, 6, 6))`` where
    ``M = ljacinv(e) · blockdiag(Rᵀ, Rᵀ)`` maps the world-aligned site Jacobian to mink's task
    Jacobian (up to its sign, which the objective squares away with the error's).
    """
    rt = ee_rot.transpose(0, 2, 1)
    omega = np.einsum("nij,nj->ni", rt, quat_to_rotvec(drot))
    p_bt = np.einsum("nij,nj->ni", rt, dpos)
    theta = np.linalg.norm(omega, axis=1)
    t2 = theta * theta
    s = _skew(omega)
    s2 = s @ s
    eye = np.eye(3)[None]
    half = 0.5 * np.maximum(theta, 1e-6)
    vinv_c = np.where(
        t2 < 1e-12, 1.0 / 12.0, (1.0 - half * np.cos(half) / np.sin(half)) / np.maximum(t2, 1e-12)
    )
    v = np.einsum("nij,nj->ni", eye - 0.5 * s + vinv_c[:, None, None] * s2, p_bt)
    err = np.concatenate([v, omega], axis=1)
    safe = np.maximum(theta, 1e-6)
    beta = np.where(
        t2 < 1e-12,
        1.0 / 12.0,
        (1.0 - safe * np.sin(safe) / (2.0 * (1.0 - np.cos(safe)))) / np.maximum(t2, 1e-12),
    )
    jinv = eye - 0.5 * s + beta[:, None, None] * s2  # SO(3)'s left Jacobian inverse at ω
    # mink's _getQ: the coupling of translation and rotation in SE(3)'s left Jacobian.
    t4 = t2 * t2
    b = np.where(
        t2 < 1e-12, 1.0 / 6.0 + t2 / 120.0, (safe - np.sin(safe)) / np.maximum(t2 * safe, 1e-18)
    )
    c = np.where(
        t2 < 1e-12,
        -1.0 / 24.0 + t2 / 720.0,
        (1.0 - 0.5 * t2 - np.cos(safe)) / np.maximum(t4, 1e-24),
    )
    d = np.where(
        t2 < 1e-12,
        -1.0 / 60.0,
        (2.0 * safe - 3.0 * np.sin(safe) + safe * np.cos(safe))
        / np.maximum(2.0 * t4 * safe, 1e-30),
    )
    vv, ww = _skew(v), s
    vw = vv @ ww
    wv = vw.transpose(0, 2, 1)
    wvw = wv @ ww
    vww = vw @ ww
    q = (
        0.5 * vv
        + b[:, None, None] * (wv + vw + wvw)
        - c[:, None, None] * (vww - vww.transpose(0, 2, 1) - 3.0 * wvw)
        + d[:, None, None] * (wvw @ ww + ww @ wvw)
    )
    ljacinv = np.zeros((len(err), 6, 6))
    ljacinv[:, :3, :3] = jinv
    ljacinv[:, :3, 3:] = -jinv @ q @ jinv
    ljacinv[:, 3:, 3:] = jinv
    ljacinv[t2 < 1e-12] = np.eye(6)  # mink: the identity below its epsilon
    rot = np.zeros((len(err), 6, 6))
    rot[:, :3, :3] = rt
    rot[:, 3:, 3:] = rt
    return err, ljacinv @ rot


def box_qp(h: np.ndarray, g: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """argmin ½xᵀHx + gᵀx s.t. lo ≤ x ≤ hi, for a batch: H (B, n, n) positive definite, g, lo, hi
    (B, n), lo ≤ 0 ≤ hi. The primal active-set method (Nocedal & Wright, Algorithm 16.3),
    vectorised over the batch: from x = 0, solve with the working set's bounds fixed, step to the
    first bound in the way (and add it), or, at the working set's optimum, drop the bound with the
    most negative multiplier; a world stops once every multiplier is ≥ 0. Finite for a strictly
    convex problem (at most a few times n iterations); it is the exact optimum mink's QP solver
    finds under the same bounds."""
    b, n = g.shape
    eye = np.broadcast_to(np.eye(n), (b, n, n))
    x = np.clip(np.zeros((b, n)), lo, hi)
    at_lo, at_hi = x <= lo, x >= hi
    at_lo &= ~at_hi
    running = np.ones(b, dtype=bool)
    for _ in range(_ACTIVE_SET_ITERATIONS):
        if not running.any():
            break
        active = at_lo | at_hi
        system = np.where(active[:, :, None], eye, h)
        rhs = np.where(at_lo, lo, np.where(at_hi, hi, -g))
        target = np.linalg.solve(system, rhs[..., None])[..., 0]
        step = np.where(running[:, None], target - x, 0.0)
        moving = np.abs(step).max(axis=1) > 1e-12
        # Worlds that move: the longest step within the bounds, and the bound that blocks it.
        with np.errstate(divide="ignore", invalid="ignore"):
            room = np.where(step < 0, (lo - x) / step, np.where(step > 0, (hi - x) / step, np.inf))
        room = np.where(active, np.inf, np.maximum(room, 0.0))
        block = np.argmin(room, axis=1)
        alpha = np.minimum(1.0, room[np.arange(b), block])
        x = x + np.where(moving[:, None], alpha[:, None] * step, 0.0)
        blocked = moving & (alpha < 1.0)
        rows = np.flatnonzero(blocked)
        to_lo = step[rows, block[rows]] < 0
        at_lo[rows[to_lo], block[rows[to_lo]]] = True
        at_hi[rows[~to_lo], block[rows[~to_lo]]] = True
        # Worlds at their working set's optimum (not blocked): the multipliers decide.
        still = running & ~blocked
        grad = np.einsum("bij,bj->bi", h, x) + g
        mult = np.where(at_lo, grad, np.where(at_hi, -grad, np.inf))
        worst = np.argmin(mult, axis=1)
        negative = still & (mult[np.arange(b), worst] < -1e-12)
        rows = np.flatnonzero(negative)
        at_lo[rows, worst[rows]] = False
        at_hi[rows, worst[rows]] = False
        running &= blocked | negative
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
        ee_quat: np.ndarray,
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
            ee_quat: (N, 4) its orientation, wxyz.
            anchors, axes: (N, 7, 3) the arm joints' world anchors [m] and unit axes there.
            dpos: (N, 3) world-frame ee displacement [m].
            drot: (N, 4) unit quaternions wxyz, the world-frame ee rotation.

        Returns:
            (N, 7) the new command, within MAX_LEAD of ``measured`` and the joint limits.
        """
        jp = np.cross(axes, (ee_pos[:, None, :] - anchors))  # (N, 7, 3): column j is axis × r
        site_jac = np.concatenate([jp, axes], axis=2).transpose(0, 2, 1)  # (N, 6, 7), world-aligned
        err, to_task = se3_error_and_map(quat_to_mat(ee_quat), dpos, drot)
        jac = to_task @ site_jac  # mink's FrameTask Jacobian (its sign squared away)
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
        return np.clip(q, self.lower, self.upper)
