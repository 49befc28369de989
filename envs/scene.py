"""Named handles into one compiled scene: ids and qpos addresses looked up once per model."""

from __future__ import annotations

import mujoco
import numpy as np

from morphgym import constants as C
from morphgym.controller import joint_qpos_indices
from morphgym.spatial import mat_to_quat


class Scene:
    """Read-only views of the parts of a model that tasks, experts and observations use."""

    def __init__(self, model: mujoco.MjModel) -> None:
        self.model = model
        self.arm_qpos = joint_qpos_indices(model, C.ARM_JOINT_NAMES)  # (7,)
        self.finger_qpos = joint_qpos_indices(model, ("finger_left", "finger_right"))  # (2,)
        self.door_qpos = joint_qpos_indices(
            model, tuple(f"door_{n}_hinge" for n in C.CABINET_NAMES)
        )  # (2,)
        obj_joint = model.joint("object_joint").id
        self.object_qpos = int(model.jnt_qposadr[obj_joint])  # 7 entries: xyz, quat wxyz
        self.object_dof = int(model.jnt_dofadr[obj_joint])  # 6 entries
        self.object_geom = model.geom("object").id
        self.object_body = model.body("object").id
        self.finger_geoms = frozenset(
            (model.geom("finger_left_pad").id, model.geom("finger_right_pad").id)
        )
        self.ee_site = model.site("ee").id
        self.arm_bodies = frozenset(
            model.body(n).id for n in (*C.LINKS[1:], "finger_left", "finger_right")
        )
        self.arm_actuators = np.array([model.actuator(n).id for n in C.ARM_JOINT_NAMES])
        self.finger_actuators = np.array(
            [model.actuator("finger_left").id, model.actuator("finger_right").id]
        )
        self.goal_mocap = (
            int(model.body_mocapid[model.body("goal").id]) if _has_body(model, "goal") else -1
        )
        self.interior_sites = [model.site(f"cabinet_{n}_interior").id for n in C.CABINET_NAMES]
        self.cabinet_bodies = [model.body(f"cabinet_{n}").id for n in C.CABINET_NAMES]
        self.door_geoms = [model.geom(f"door_{n}").id for n in C.CABINET_NAMES]

    # --------------------------------------------------------------------- state readers
    def ee_pos(self, data: mujoco.MjData) -> np.ndarray:
        return data.site_xpos[self.ee_site].copy()

    def ee_quat(self, data: mujoco.MjData) -> np.ndarray:
        return mat_to_quat(data.site_xmat[self.ee_site])

    def object_pose(self, data: mujoco.MjData) -> np.ndarray:
        """(7,) object position [m] and quaternion wxyz, straight from the free joint."""
        return data.qpos[self.object_qpos : self.object_qpos + 7].copy()

    def finger_contact(self, data: mujoco.MjData) -> bool:
        """Whether a finger pad touches the object."""
        for i in range(data.ncon):
            g1, g2 = data.contact.geom1[i], data.contact.geom2[i]
            if (g1 == self.object_geom and g2 in self.finger_geoms) or (
                g2 == self.object_geom and g1 in self.finger_geoms
            ):
                return True
        return False

    def inside_cabinet(self, data: mujoco.MjData, index: int, point: np.ndarray) -> bool:
        """Whether a world point lies inside cabinet ``index``'s interior box."""
        site = self.interior_sites[index]
        local = data.site_xmat[site].reshape(3, 3).T @ (point - data.site_xpos[site])
        return bool(np.all(np.abs(local) <= self.model.site_size[site]))

    def interior_center(self, data: mujoco.MjData, index: int) -> np.ndarray:
        return data.site_xpos[self.interior_sites[index]].copy()


def _has_body(model: mujoco.MjModel, name: str) -> bool:
    return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name) >= 0
