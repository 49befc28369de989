"""End-effector displacement control: action → target pose → mink IK → arm joint position targets.

Each env step, the target pose is the pose of the *commanded* configuration (the IK's own last solution,
which the position servos hold) displaced by the action; mink solves one differential-IK step towards it
under joint limits, joint speed limits and collision avoidance between the arm and the table, the cabinet
carcasses and the robot's own body. Anchoring on the commanded configuration (not the measured one) makes
a zero action hold the arm still under load; the command is kept within ``MAX_LEAD`` of the measured
joints so that a blocked arm does not wind up.
"""

from __future__ import annotations

import mink
import mujoco
import numpy as np

from morphgym import constants as C
from morphgym.mjcf import ARM_COLLISION_GEOMS, OBSTACLE_GEOMS

MAX_LEAD = 0.25  # how far the commanded arm joints may lead the measured ones [rad]
IK_CONVERGED = 1e-3  # a multi-iteration solve stops when no joint moves more than this [rad]
_SOLVER = "daqp"


def joint_qpos_indices(model: mujoco.MjModel, names: tuple[str, ...]) -> np.ndarray:
    """qpos addresses of single-dof joints, looked up through ``jnt_qposadr``."""
    return np.array([model.jnt_qposadr[model.joint(n).id] for n in names], dtype=np.int64)


class IKController:
    """mink differential IK for the 7-DoF arm of one compiled model.

    Args:
        model: the compiled scene (any design); the controller keeps its own ``mink.Configuration``.
        dt: control period [s]; joint speeds are limited to ``ARM_MAX_VELOCITY`` over it.
    """

    def __init__(self, model: mujoco.MjModel, dt: float = 1.0 / C.CONTROL_HZ) -> None:
        self.model = model
        self.dt = dt
        self.arm_qpos = joint_qpos_indices(model, C.ARM_JOINT_NAMES)  # (7,)
        self.arm_dof = np.array([model.jnt_dofadr[model.joint(n).id] for n in C.ARM_JOINT_NAMES])
        lo, hi = model.jnt_range[[model.joint(n).id for n in C.ARM_JOINT_NAMES]].T
        self.arm_lower, self.arm_upper = lo.copy(), hi.copy()  # (7,) [rad]
        self._limited_qpos = np.array(
            [model.jnt_qposadr[j] for j in range(model.njnt) if model.jnt_limited[j]]
        )
        self._limited_range = model.jnt_range[
            [j for j in range(model.njnt) if model.jnt_limited[j]]
        ]
        self.configuration = mink.Configuration(model)
        self.ee_task = mink.FrameTask(
            "ee", "site", position_cost=1.0, orientation_cost=0.5, lm_damping=1e-2
        )
        # The posture task resolves the arm's redundancy: it damps the joints and unwinds the three
        # roll joints towards zero, which keeps them away from their limits over long motions.
        cost = np.zeros(model.nv)
        cost[self.arm_dof] = 1e-3
        self._roll_idx = [i for i, n in enumerate(C.ARM_JOINT_NAMES) if n.endswith("roll")]
        cost[self.arm_dof[self._roll_idx]] = 2e-2
        cost[self.arm_dof[[3, 5]]] = 5e-3  # elbow flex and wrist pitch, towards a relaxed bend
        self.posture_task = mink.PostureTask(model, cost=cost)
        velocities = {name: C.ARM_MAX_VELOCITY for name in C.ARM_JOINT_NAMES}
        self.limits: list[mink.Limit] = [
            mink.ConfigurationLimit(model),
            mink.VelocityLimit(model, velocities),
            mink.CollisionAvoidanceLimit(
                model,
                geom_pairs=[(list(ARM_COLLISION_GEOMS), list(OBSTACLE_GEOMS))],
                minimum_distance_from_collisions=0.004,
                collision_detection_distance=0.04,
            ),
        ]
        self.q_cmd = np.zeros(7)  # commanded arm joints [rad]
        # A second configuration for forward kinematics only, so that reading the anchor pose for
        # the observation leaves ``self.configuration`` (and what the experts read from it) alone.
        self._fk = mink.Configuration(model)

    def _ik_qpos(self, qpos: np.ndarray, arm: np.ndarray) -> np.ndarray:
        """A full qpos for the IK model: ``arm`` for the arm, the rest clipped into its limits."""
        q = qpos.copy()
        q[self._limited_qpos] = np.clip(
            q[self._limited_qpos], self._limited_range[:, 0], self._limited_range[:, 1]
        )
        q[self.arm_qpos] = np.clip(arm, self.arm_lower, self.arm_upper)
        return q

    def reset(self, data: mujoco.MjData) -> None:
        """Starts commanding the measured arm configuration."""
        self.q_cmd = np.clip(data.qpos[self.arm_qpos], self.arm_lower, self.arm_upper)
        self.configuration.update(self._ik_qpos(data.qpos, self.q_cmd))

    def _set_posture_target(self) -> None:
        target = self.configuration.q.copy()
        target[self.arm_qpos[self._roll_idx]] = 0.0
        target[self.arm_qpos[[3, 5]]] = (1.0, 0.0)
        self.posture_task.set_target(target)

    def commanded_ee_pose(self) -> mink.SE3:
        """World pose of site ``ee`` in the commanded configuration (as of the last update)."""
        return self.configuration.get_transform_frame_to_world("ee", "site")

    def anchor_ee_pose(self, data: mujoco.MjData) -> mink.SE3:
        """World pose of site ``ee`` in the configuration the next :meth:`step` anchors on.

        That is the pose of ``q_cmd`` (the clipped command the servos hold), computed exactly as
        :meth:`step` computes its anchor, without touching :attr:`configuration`.
        """
        self._fk.update(self._ik_qpos(data.qpos, self.q_cmd))
        return self._fk.get_transform_frame_to_world("ee", "site")

    def _solve(self, iterations: int, dt: float) -> None:
        tasks = [self.ee_task, self.posture_task]
        for _ in range(iterations):
            self._set_posture_target()
            try:
                vel = mink.solve_ik(
                    self.configuration, tasks, dt, _SOLVER, 1e-3, limits=self.limits
                )
            except mink.NoSolutionFound:
                # The collision constraints can be infeasible when a contact has already pushed the
                # arm against an obstacle: then move under the joint limits alone, and hold still
                # if even that fails.
                try:
                    vel = mink.solve_ik(
                        self.configuration, tasks, dt, _SOLVER, 1e-3, limits=self.limits[:2]
                    )
                except mink.NoSolutionFound:
                    vel = np.zeros(self.model.nv)
            self.configuration.integrate_inplace(vel, dt)
            # A reset-time solve stops once it has converged (typically after 20-40 of 80
            # iterations); the env step's single iteration is unaffected.
            if iterations > 1 and float(np.max(np.abs(vel))) * dt < IK_CONVERGED:
                return

    def step(self, data: mujoco.MjData, dpos: np.ndarray, drot: np.ndarray) -> np.ndarray:
        """One control step.

        Args:
            data: the simulation state (the measured joints bound the command's lead).
            dpos: (3,) world-frame displacement of the ee [m].
            drot: (4,) unit quaternion wxyz, world-frame rotation applied to the ee orientation.

        Returns:
            (7,) arm joint position targets [rad].
        """
        self.configuration.update(self._ik_qpos(data.qpos, self.q_cmd))
        pose = self.commanded_ee_pose()
        target = mink.SE3.from_rotation_and_translation(
            mink.SO3(np.asarray(drot, dtype=np.float64)) @ pose.rotation(),
            pose.translation() + np.asarray(dpos, dtype=np.float64),
        )
        self.ee_task.set_target(target)
        self._solve(1, self.dt)
        measured = data.qpos[self.arm_qpos]
        q = np.clip(self.configuration.q[self.arm_qpos], measured - MAX_LEAD, measured + MAX_LEAD)
        self.q_cmd = np.clip(q, self.arm_lower, self.arm_upper)
        return self.q_cmd

    def solve_pose(
        self, qpos: np.ndarray, position: np.ndarray, quat: np.ndarray, iterations: int = 80
    ) -> np.ndarray:
        """Arm joints [rad] (7,) that bring ``ee`` to a pose, from the arm joints in ``qpos``.

        Used to place the arm at reset; the result respects joint limits and keeps clear of the
        obstacles, and is the closest the design gets when the pose is out of its reach.
        """
        self.configuration.update(self._ik_qpos(qpos, qpos[self.arm_qpos]))
        self.ee_task.set_target(
            mink.SE3.from_rotation_and_translation(mink.SO3(np.asarray(quat, float)), position)
        )
        self._solve(iterations, self.dt)
        return self.configuration.q[self.arm_qpos].copy()
