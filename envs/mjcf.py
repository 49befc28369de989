"""MJCF generation: the whole scene (robot of a given morphology, table, object, cabinets, cameras).

Built with MuJoCo's ``MjSpec``; :func:`build_mjcf` returns the XML string, which
``mujoco.MjModel.from_xml_string`` compiles on its own, and :func:`build_model` compiles it (cached per
design and task, since a design switch must be fast).

The geometry contract (docs/contracts.md): with all joints at zero, link k's length is the distance between
the world positions of body k's origin and body k+1's origin; the gripper's runs from body ``gripper`` to site
``ee``. Each child body sits at ``length * direction`` in its parent, so delta k changes length k only.
"""

from __future__ import annotations

import functools
import hashlib

import mujoco
import numpy as np

from morphgym import constants as C
from morphgym.errors import EnvConfigError
from morphgym.morphology import MorphLike, Morphology
from morphgym.task_table import TASK_TABLE

#: Task names in the order of the one-hot ``task`` observation (from the task table).
TASKS: tuple[str, ...] = tuple(spec.name for spec in TASK_TABLE)
ROBOT_GEOM_GROUP = 1  # visual group of every robot geom

_RGBA_ROBOT = (0.82, 0.84, 0.86, 1.0)
_RGBA_JOINT = (0.25, 0.27, 0.30, 1.0)
_RGBA_GRIPPER = (0.20, 0.22, 0.25, 1.0)
# The hand's markers: a yellow palm and a red (left) and a blue (right) finger, so that the onboard
# camera sees where the hand is and which way it turns (docs/robot.md, "Look").
_RGBA_PALM = (1.0, 0.85, 0.10, 1.0)
_RGBA_FINGERS = {"left": (1.0, 0.10, 0.10, 1.0), "right": (0.10, 0.40, 1.0, 1.0)}
_RGBA_OBJECT = (0.90, 0.25, 0.15, 1.0)
_RGBA_CABINET = (0.55, 0.42, 0.30, 1.0)
_RGBA_DOOR = (0.66, 0.52, 0.38, 1.0)
_RGBA_GOAL = (0.10, 0.85, 0.30, 0.6)

# The links that are rigid bodies of the arm chain (the torso is welded to the base).
ARM_LINKS: tuple[str, ...] = C.LINKS[1:]
# Geoms the IK controller keeps clear of the obstacles below (the arm and the hand).
ARM_COLLISION_GEOMS: tuple[str, ...] = (
    *(f"{link}_geom" for link in ("bicep", "elbow", "forearm", "wrist", "gripper")),
    "palm",
    "finger_left_pad",
    "finger_right_pad",
)
# Static geoms the arm must not hit: the table, the cabinet carcasses and the robot's own body.
OBSTACLE_GEOMS: tuple[str, ...] = (
    "table_top",
    "base_geom",
    "torso_geom",
    "neck_geom",
    "head_geom",
    *(
        f"cabinet_{name}_{part}"
        for name in C.CABINET_NAMES
        for part in ("floor", "roof", "back", "side_a", "side_b")
    ),
)


def _check_task(task: str) -> str:
    if task not in TASKS:
        raise EnvConfigError(f"unknown task {task!r}; valid tasks are {list(TASKS)}")
    return task


def _look_at_quat(pos: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Quaternion (wxyz) of a MuJoCo camera at ``pos`` looking at ``target`` with z up in the image."""
    forward = target - pos
    forward = forward / np.linalg.norm(forward)
    right = np.cross(forward, np.array([0.0, 0.0, 1.0]))
    right = right / np.linalg.norm(right)
    up = np.cross(right, forward)
    # MuJoCo cameras look along -z, with +x to the right of the image and +y up.
    mat = np.column_stack([right, up, -forward])
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, mat.reshape(-1))
    return quat


def _pitch_down_quat(pitch: float) -> np.ndarray:
    """Quaternion of a camera that looks along +x, tilted ``pitch`` [rad] below the horizon."""
    forward = np.array([np.cos(pitch), 0.0, -np.sin(pitch)])
    return _look_at_quat(np.zeros(3), forward)


def _capsule(
    body: mujoco.MjsBody,
    name: str,
    length: float,
    direction: tuple,
    radius: float,
    rgba: tuple = _RGBA_ROBOT,
) -> None:
    end = length * np.asarray(direction, dtype=float)
    body.add_geom(
        name=name,
        type=mujoco.mjtGeom.mjGEOM_CAPSULE,
        fromto=[0.0, 0.0, 0.0, *end],
        size=[radius, 0.0, 0.0],
        rgba=rgba,
        density=C.LINK_DENSITY,
    )


def _box(body: mujoco.MjsBody, name: str, pos, half, rgba, **kwargs) -> mujoco.MjsGeom:
    return body.add_geom(
        name=name,
        type=mujoco.mjtGeom.mjGEOM_BOX,
        pos=list(pos),
        size=list(half),
        rgba=rgba,
        **kwargs,
    )


def _add_assets(spec: mujoco.MjSpec) -> None:
    spec.add_texture(
        name="sky",
        type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
        rgb1=[0.75, 0.82, 0.90],
        rgb2=[0.30, 0.35, 0.42],
        width=128,
        height=128,
    )
    spec.add_texture(
        name="checker",
        type=mujoco.mjtTexture.mjTEXTURE_2D,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
        rgb1=[0.42, 0.44, 0.46],
        rgb2=[0.36, 0.38, 0.40],
        width=256,
        height=256,
    )
    floor = spec.add_material(name="floor", texrepeat=[6.0, 6.0], reflectance=0.0)
    floor.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "checker"


def _add_options(spec: mujoco.MjSpec) -> None:
    spec.modelname = "morphgym"
    spec.compiler.degree = False  # every angle in this file is in radians
    spec.option.timestep = C.TIMESTEP
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.impratio = 10.0
    # Shadows and multisampling make a CPU render ~40x slower; the onboard image needs neither.
    spec.visual.quality.shadowsize = 0
    spec.visual.quality.offsamples = 0
    # Capsules and spheres are tessellated: coarser meshes keep many round geoms cheap on llvmpipe.
    spec.visual.quality.numslices = 12
    spec.visual.quality.numstacks = 6
    spec.visual.quality.numquads = 1
    spec.visual.global_.offwidth = C.OVERVIEW_SIZE[1]
    spec.visual.global_.offheight = C.OVERVIEW_SIZE[0]
    spec.visual.map.znear = 0.01
    spec.visual.headlight.ambient = [0.35, 0.35, 0.35]
    spec.visual.headlight.diffuse = [0.45, 0.45, 0.45]


def _add_world(spec: mujoco.MjSpec) -> None:
    world = spec.worldbody
    world.add_light(
        name="sun",
        pos=[0.5, -0.5, 2.5],
        dir=[-0.2, 0.2, -1.0],
        castshadow=False,
        diffuse=[0.6, 0.6, 0.6],
        type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
    )
    world.add_geom(
        name="floor",
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[3.0, 3.0, 1.0],
        material="floor",
    )
    xlo, xhi = C.TABLE_X
    ylo, yhi = C.TABLE_Y
    half = ((xhi - xlo) / 2, (yhi - ylo) / 2, C.TABLE_THICKNESS / 2)
    center = ((xhi + xlo) / 2, (yhi + ylo) / 2, C.TABLE_HEIGHT - C.TABLE_THICKNESS / 2)
    _box(world, "table_top", center, half, (0.62, 0.50, 0.36, 1.0))
    leg_half = (0.025, 0.025, (C.TABLE_HEIGHT - C.TABLE_THICKNESS) / 2)
    for i, (x, y) in enumerate(
        [
            (xlo + 0.04, ylo + 0.04),
            (xlo + 0.04, yhi - 0.04),
            (xhi - 0.04, ylo + 0.04),
            (xhi - 0.04, yhi - 0.04),
        ]
    ):
        _box(
            world,
            f"table_leg{i}",
            (x, y, leg_half[2]),
            leg_half,
            (0.35, 0.28, 0.20, 1.0),
            contype=0,
            conaffinity=0,
        )
    # Over the robot's right shoulder: the arm, both cabinet openings and the doors in view.
    target = np.array([0.45, 0.05, C.TABLE_HEIGHT + 0.05])
    pos = np.array([-0.45, -1.35, 1.95])
    world.add_camera(
        name="overview", pos=list(pos), quat=list(_look_at_quat(pos, target)), fovy=45.0
    )


def _add_cabinets(spec: mujoco.MjSpec) -> None:
    depth, width, height = C.CABINET_SIZE
    t = C.CABINET_WALL
    for name, (cx, cy) in zip(C.CABINET_NAMES, C.CABINET_CENTERS_XY):
        body = spec.worldbody.add_body(name=f"cabinet_{name}", pos=[cx, cy, C.TABLE_HEIGHT])
        rgba = _RGBA_CABINET
        _box(body, f"cabinet_{name}_floor", (0, 0, t / 2), (depth / 2, width / 2, t / 2), rgba)
        _box(
            body,
            f"cabinet_{name}_roof",
            (0, 0, height - t / 2),
            (depth / 2, width / 2, t / 2),
            rgba,
        )
        _box(
            body,
            f"cabinet_{name}_back",
            (depth / 2 - t / 2, 0, height / 2),
            (t / 2, width / 2, height / 2),
            rgba,
        )
        _box(
            body,
            f"cabinet_{name}_side_a",
            (0, width / 2 - t / 2, height / 2),
            (depth / 2, t / 2, height / 2),
            rgba,
        )
        _box(
            body,
            f"cabinet_{name}_side_b",
            (0, -width / 2 + t / 2, height / 2),
            (depth / 2, t / 2, height / 2),
            rgba,
        )
        body.add_site(
            name=f"cabinet_{name}_interior",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            pos=[-t / 2, 0, height / 2],
            size=[depth / 2 - t / 2, width / 2 - t, height / 2 - t],
            rgba=[0, 0, 0, 0],
        )
        # The door hangs on the cabinet's outer edge and swings open towards the robot, so an open
        # door stands beside the workspace, not in the arm's way; the hinge axis is mirrored so that
        # a positive angle always opens it.
        sign = 1.0 if cy > 0 else -1.0  # side of the hinge in the cabinet frame
        door = body.add_body(
            name=f"door_{name}", pos=[-depth / 2 - t / 2 - 0.003, sign * width / 2, 0.0]
        )
        door.add_joint(
            name=f"door_{name}_hinge",
            type=mujoco.mjtJoint.mjJNT_HINGE,
            axis=[0.0, 0.0, -sign],
            range=[0.0, C.DOOR_MAX_OPENING],
            limited=mujoco.mjtLimited.mjLIMITED_TRUE,
            damping=C.DOOR_DAMPING,
            frictionloss=C.DOOR_FRICTIONLOSS,
            armature=0.01,
        )
        span = -sign * (width - 0.006)
        _box(
            door,
            f"door_{name}",
            (0, span / 2, height / 2 + 0.002),
            (t / 2, abs(span) / 2, height / 2 - 0.004),
            _RGBA_DOOR,
            mass=0.8,
        )
        _box(
            door,
            f"door_{name}_handle",
            (-t / 2 - 0.012, span - np.sign(span) * 0.03, height / 2),
            (0.012, 0.01, 0.04),
            _RGBA_JOINT,
            mass=0.05,
        )


def _add_object(spec: mujoco.MjSpec) -> None:
    body = spec.worldbody.add_body(name="object", pos=[0.44, 0.0, C.TABLE_HEIGHT + C.OBJECT_HALF])
    body.add_freejoint(name="object_joint")
    h = C.OBJECT_HALF
    _box(
        body,
        "object",
        (0, 0, 0),
        (h, h, h),
        _RGBA_OBJECT,
        mass=C.OBJECT_MASS,
        condim=4,
        friction=[1.5, 0.02, 0.002],
    )


def _add_goal(spec: mujoco.MjSpec) -> None:
    body = spec.worldbody.add_body(name="goal", mocap=True, pos=[0.45, 0.0, C.TABLE_HEIGHT + 0.3])
    body.add_site(
        name="goal", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.02, 0, 0], rgba=_RGBA_GOAL
    )
    # A short bar along the goal's approach axis (the ee x axis) shows the required orientation.
    body.add_site(
        name="goal_axis",
        type=mujoco.mjtGeom.mjGEOM_CAPSULE,
        fromto=[0, 0, 0, 0.06, 0, 0],
        size=[0.006, 0, 0],
        rgba=_RGBA_GOAL,
    )


def _add_robot(spec: mujoco.MjSpec, morph: Morphology) -> None:
    lengths = morph.lengths()
    base = spec.worldbody.add_body(name="base", pos=[0.0, 0.0, 0.0])
    bx, by, bz = C.BASE_HALF
    _box(base, "base_geom", (0, 0, bz), (bx, by, bz), (0.30, 0.32, 0.35, 1.0))
    for i, (x, y) in enumerate(
        [(bx - 0.06, by), (bx - 0.06, -by), (-bx + 0.06, by), (-bx + 0.06, -by)]
    ):
        base.add_geom(
            name=f"wheel{i}",
            type=mujoco.mjtGeom.mjGEOM_CYLINDER,
            pos=[x, y, 0.06],
            quat=[np.sqrt(0.5), np.sqrt(0.5), 0, 0],
            size=[0.06, 0.02, 0],
            rgba=_RGBA_JOINT,
            contype=0,
            conaffinity=0,
        )

    torso_len = lengths["torso"]
    torso = base.add_body(name="torso", pos=list(C.TORSO_ORIGIN))
    # The column stops below the shoulder so the upper arm clears it in the zero pose.
    torso.add_geom(
        name="torso_geom",
        type=mujoco.mjtGeom.mjGEOM_CAPSULE,
        fromto=[0, 0, 0, 0, 0, max(torso_len - 0.16, 0.02)],
        size=[C.LINK_RADII["torso"], 0, 0],
        rgba=_RGBA_ROBOT,
    )
    head_z = torso_len + C.HEAD_ABOVE_SHOULDER
    torso.add_geom(
        name="neck_geom",
        type=mujoco.mjtGeom.mjGEOM_CAPSULE,
        fromto=[0, 0, torso_len + 0.07, 0, 0, head_z],
        size=[0.035, 0, 0],
        rgba=_RGBA_JOINT,
    )
    head = torso.add_body(name="head", pos=[0.0, 0.0, head_z])
    head.add_geom(
        name="head_geom",
        type=mujoco.mjtGeom.mjGEOM_SPHERE,
        size=[C.HEAD_RADIUS, 0, 0],
        rgba=_RGBA_ROBOT,
    )
    # The mount is part of the design (its deltas are zero on today's mount: the same numbers).
    forward, _, up = C.CAMERA_OFFSET
    head.add_camera(
        name="onboard",
        pos=[forward + morph.camera_forward, C.CAMERA_OFFSET[1], up + morph.camera_height],
        quat=list(_pitch_down_quat(C.CAMERA_PITCH + morph.camera_pitch)),
        fovy=C.CAMERA_FOVY,
    )
    head.add_geom(  # the lens, visual only
        name="lens",
        type=mujoco.mjtGeom.mjGEOM_CYLINDER,
        pos=[C.HEAD_RADIUS - 0.01, 0, 0],
        quat=[np.sqrt(0.5), 0, np.sqrt(0.5), 0],
        size=[0.025, 0.012, 0],
        rgba=[0.05, 0.05, 0.08, 1],
        contype=0,
        conaffinity=0,
    )

    joints_by_body: dict[str, list] = {}
    for jname, bname, axis, jrange in C.ARM_JOINTS:
        joints_by_body.setdefault(bname, []).append((jname, axis, jrange))

    parent, offset = torso, C.LINK_DIRECTIONS["torso"]
    parent_len = torso_len
    for link in ARM_LINKS:
        body = parent.add_body(name=link, pos=list(parent_len * np.asarray(offset)), gravcomp=1.0)
        for jname, axis, jrange in joints_by_body.get(link, []):
            body.add_joint(
                name=jname,
                type=mujoco.mjtJoint.mjJNT_HINGE,
                axis=list(axis),
                range=list(jrange),
                limited=mujoco.mjtLimited.mjLIMITED_TRUE,
                armature=C.ARM_ARMATURE,
                damping=C.ARM_DAMPING,
            )
        body.add_geom(  # the joint housing, visual only
            name=f"{link}_housing",
            type=mujoco.mjtGeom.mjGEOM_SPHERE,
            size=[C.LINK_RADII[link] * 1.12, 0, 0],
            rgba=_RGBA_JOINT,
            contype=0,
            conaffinity=0,
            density=0.0,
        )
        if link == "gripper":
            _add_hand(body, lengths["gripper"])
        else:
            _capsule(
                body, f"{link}_geom", lengths[link], C.LINK_DIRECTIONS[link], C.LINK_RADII[link]
            )
        parent, offset, parent_len = body, C.LINK_DIRECTIONS[link], lengths[link]

    for (jname, _, _, jrange), kp, flim in zip(C.ARM_JOINTS, C.ARM_KP, C.ARM_FORCE_LIMIT):
        act = spec.add_actuator(
            name=jname,
            target=jname,
            trntype=mujoco.mjtTrn.mjTRN_JOINT,
            ctrlrange=list(jrange),
            ctrllimited=mujoco.mjtLimited.mjLIMITED_TRUE,
            forcerange=[-flim, flim],
            forcelimited=mujoco.mjtLimited.mjLIMITED_TRUE,
        )
        act.set_to_position(kp=kp, dampratio=1.0)
    for side in ("left", "right"):
        act = spec.add_actuator(
            name=f"finger_{side}",
            target=f"finger_{side}",
            trntype=mujoco.mjtTrn.mjTRN_JOINT,
            ctrlrange=[0.0, C.FINGER_MAX_OPENING],
            ctrllimited=mujoco.mjtLimited.mjLIMITED_TRUE,
            forcerange=[-C.FINGER_FORCE_LIMIT, C.FINGER_FORCE_LIMIT],
            forcelimited=mujoco.mjtLimited.mjLIMITED_TRUE,
        )
        act.set_to_position(kp=C.FINGER_KP, dampratio=1.0)
    spec.add_exclude(bodyname1="finger_left", bodyname2="finger_right")
    # The robot's geoms form their own visual group, so that a render can leave the robot out (the
    # occlusion measure of morphgym.inspect); cameras show groups 0-2 by default.
    for geom in base.find_all(mujoco.mjtObj.mjOBJ_GEOM):
        geom.group = ROBOT_GEOM_GROUP
    # The torso is welded to the world, so MuJoCo's parent-child filter does not cover the shoulder.
    spec.add_exclude(bodyname1="torso", bodyname2="shoulder")
    # Short elbow and wrist links put their neighbours' capsules in contact at the joint housings.
    chain = list(ARM_LINKS)
    for a, b in zip(chain, chain[2:]):
        spec.add_exclude(bodyname1=a, bodyname2=b)


def _add_hand(gripper: mujoco.MjsBody, length: float) -> None:
    """Stem, palm, two sliding fingers and the grasp site ``ee`` at ``length`` along +x."""
    pad_center = length + C.FINGER_TIP_BEYOND_EE - C.FINGER_LENGTH / 2
    palm_x = pad_center - C.FINGER_LENGTH / 2 - C.PALM_HALF[0]
    stem_end = max(palm_x - C.PALM_HALF[0], 0.01)
    _capsule(
        gripper, "gripper_geom", stem_end, (1.0, 0.0, 0.0), C.LINK_RADII["gripper"], _RGBA_GRIPPER
    )
    _box(gripper, "palm", (palm_x, 0, 0), C.PALM_HALF, _RGBA_PALM, density=C.LINK_DENSITY)
    gripper.add_site(name="ee", pos=[length, 0, 0], size=[0.006, 0, 0], rgba=[1, 1, 0, 0])
    for side, sign in (("left", 1.0), ("right", -1.0)):
        finger = gripper.add_body(name=f"finger_{side}", pos=[pad_center, 0, 0], gravcomp=1.0)
        finger.add_joint(
            name=f"finger_{side}",
            type=mujoco.mjtJoint.mjJNT_SLIDE,
            axis=[0, sign, 0],
            range=[0.0, C.FINGER_MAX_OPENING],
            limited=mujoco.mjtLimited.mjLIMITED_TRUE,
            armature=0.01,
            damping=2.0,
        )
        _box(
            finger,
            f"finger_{side}_pad",
            (0, sign * C.FINGER_PAD_HALF[1], 0),
            C.FINGER_PAD_HALF,
            _RGBA_FINGERS[side],
            mass=C.FINGER_MASS,
            condim=4,
            friction=[1.5, 0.02, 0.002],
        )


def _spec(morph: Morphology, task: str) -> mujoco.MjSpec:
    spec = mujoco.MjSpec()
    _add_options(spec)
    _add_assets(spec)
    _add_world(spec)
    _add_cabinets(spec)
    _add_object(spec)
    if task == "reach":
        _add_goal(spec)
    _add_robot(spec, morph)
    return spec


@functools.lru_cache(maxsize=256)
def _xml(morph: Morphology, task: str) -> str:
    return _spec(morph, task).to_xml()


def build_mjcf(morph: MorphLike | None = None, task: str = "reach") -> str:
    """The MJCF XML of the whole scene for a design and a task.

    Args:
        morph: the design (anything :meth:`Morphology.from_any` takes); ``None`` is the human design.
        task: one of ``reach, pick, place, close`` (reach adds the goal marker).

    Returns:
        A self-contained XML string (no external files) that ``mujoco.MjModel.from_xml_string`` compiles.
    """
    m = Morphology.human() if morph is None else Morphology.from_any(morph)
    return _xml(m, _check_task(task))


def mjcf_sha1(morph: MorphLike | None, task: str) -> str:
    """SHA-1 of :func:`build_mjcf` (stored with every dataset episode)."""
    return hashlib.sha1(build_mjcf(morph, task).encode()).hexdigest()


@functools.lru_cache(maxsize=64)
def _model(morph: Morphology, task: str) -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_string(_xml(morph, task))


def build_model(morph: MorphLike | None = None, task: str = "reach") -> mujoco.MjModel:
    """The compiled model of :func:`build_mjcf`; cached, so treat it as read-only (copy to modify)."""
    m = Morphology.human() if morph is None else Morphology.from_any(morph)
    return _model(m, _check_task(task))
