"""Writing an episode's initial state: the object, the doors, the fingers and the arm.

The tasks draw an episode's start; a :class:`SceneWriter` writes it into ``MjData``, placing the
arm by reset-time IK. It holds one design's model, data, scene indices and IK controller and knows
nothing of Gymnasium: the tasks (``Task.setup``), ``magic perturb`` and the design inspection act on
it, and ``MorphEnv`` makes a new one whenever it loads a design (``env.writer``).
"""

from __future__ import annotations

import mujoco
import numpy as np

from morphgym import constants as C
from morphgym.controller import IKController
from morphgym.scene import Scene
from morphgym.spatial import yaw_quat


class SceneWriter:
    """Writes qpos, ctrl and the IK's state of one design's ``MjData``."""

    def __init__(
        self, model: mujoco.MjModel, data: mujoco.MjData, scene: Scene, controller: IKController
    ) -> None:
        self.model, self.data, self.scene, self.controller = model, data, scene, controller

    def forward(self) -> None:
        mujoco.mj_forward(self.model, self.data)

    def set_object(self, position: np.ndarray, quat: np.ndarray) -> None:
        adr = self.scene.object_qpos
        self.data.qpos[adr : adr + 3] = position
        self.data.qpos[adr + 3 : adr + 7] = quat
        dof = self.scene.object_dof
        self.data.qvel[dof : dof + 6] = 0.0

    def set_doors(self, openings: dict[int, float]) -> None:
        """Door angles [rad] by cabinet index; doors not named are closed."""
        for i, adr in enumerate(self.scene.door_qpos):
            self.data.qpos[adr] = openings.get(i, 0.0)

    def set_fingers(self, command: float) -> None:
        """Finger command 0 (closed) … 1 (open), as position and servo target."""
        opening = float(np.clip(command, 0.0, 1.0)) * C.FINGER_MAX_OPENING
        self.data.qpos[self.scene.finger_qpos] = opening
        self.data.ctrl[self.scene.finger_actuators] = opening

    def set_arm(self, q: np.ndarray) -> None:
        self.data.qpos[self.scene.arm_qpos] = q
        self.data.ctrl[self.scene.arm_actuators] = q

    def place_arm(self, position: np.ndarray, quat: np.ndarray, home: str) -> None:
        """Puts the arm where reset-time IK brings the ee to the given pose.

        IK runs from each seed of ``C.ARM_SEED_BENDS`` (gripper ``home`` = "down" or "forward"); the
        solution within 1 cm of the pose with the straightest wrist, the least wound rolls and the most
        room to its joint limits wins (else the nearest)."""
        ctl = self.controller
        span = ctl.arm_upper - ctl.arm_lower
        best, best_key = None, None
        for lift, elbow in C.ARM_SEED_BENDS:
            seed = np.zeros(7)
            seed[1], seed[3], seed[5] = lift, elbow, C.ARM_SEED_PITCH[home] - lift - elbow
            self.set_arm(np.clip(seed, ctl.arm_lower, ctl.arm_upper))
            q = ctl.solve_pose(self.data.qpos, position, quat)
            error = float(np.linalg.norm(ctl.commanded_ee_pose().translation() - position))
            margin = float(np.min(np.minimum(q - ctl.arm_lower, ctl.arm_upper - q) / span))
            # A straight wrist and unwound rolls: contorted starts swing (and drop the cube) later.
            bend = float(np.sum(q[[2, 4, 5, 6]] ** 2))
            key = (max(error, 0.01), bend - margin)
            if best_key is None or key < best_key:
                best, best_key = q, key
        assert best is not None  # C.ARM_SEED_BENDS is not empty
        self.set_arm(best)

    def perturb_arm(
        self,
        rng: np.random.Generator,
        noise: float,
        tries: int = 50,
        min_height: float = 0.05,
        holding: bool = False,
    ) -> None:
        """Adds uniform joint noise (±``noise`` [rad]) to the arm, redrawn until the arm touches
        nothing and the ee is ``min_height`` [m] above the table; keeps the unperturbed arm if no
        draw qualifies. ``holding``: the cube moves with the hand (:meth:`hold_object`) and its
        contacts with the fingers are allowed."""
        start = self.data.qpos[self.scene.arm_qpos].copy()
        lo, hi = self.controller.arm_lower, self.controller.arm_upper
        for _ in range(tries):
            self.set_arm(np.clip(start + rng.uniform(-noise, noise, size=7), lo, hi))
            self.forward()
            if holding:
                self.hold_object()
                self.forward()
            high = self.scene.ee_pos(self.data)[2] > C.TABLE_HEIGHT + min_height
            if high and not self._arm_touches(allow_object=holding):
                return
        self.set_arm(start)
        if holding:
            self.hold_object()

    def _arm_touches(self, allow_object: bool = False) -> bool:
        arm = self.scene.arm_bodies
        allowed = {self.scene.object_body} if allow_object else set()
        for i in range(self.data.ncon):
            b1 = self.model.geom_bodyid[self.data.contact.geom1[i]]
            b2 = self.model.geom_bodyid[self.data.contact.geom2[i]]
            if (b1 in arm and b2 not in allowed) or (b2 in arm and b1 not in allowed):
                return True
        return False

    def hold_object(self) -> None:
        """Puts the cube between the closed fingers at the grasp point, aligned with the gripper."""
        self.forward()
        ee = self.scene.ee_pos(self.data)
        xmat = self.data.site_xmat[self.scene.ee_site]  # row-major; column 1 is the finger axis
        yaw = float(np.arctan2(-xmat[1], xmat[4]))
        self.set_object(ee, yaw_quat(yaw))
        self.data.qpos[self.scene.finger_qpos] = C.OBJECT_HALF
        self.data.ctrl[self.scene.finger_actuators] = 0.0
