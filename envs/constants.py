"""Constants of the human-expert robot and of the scene: every length, limit and pose in one place.

The robot is a fixed-base mobile manipulator proportioned like the paper's Everyday Robots manipulator:
a wheeled base, a torso column with a head camera on top, a 7-DoF arm mounted on the right of the torso
and a two-finger parallel gripper. Frames: x forward (towards the table), y left, z up; the base centre
sits at the world origin on the floor.

Units: lengths [m], angles [rad], masses [kg], gains [N·m/rad] or [N/m].
"""

from __future__ import annotations

import math
from typing import Final

# ---------------------------------------------------------------------------- morphology
#: The seven optimised links, in chain order.
LINKS: Final[tuple[str, ...]] = (
    "torso",
    "shoulder",
    "bicep",
    "elbow",
    "forearm",
    "wrist",
    "gripper",
)

#: Allowed delta on each link's length [m] (the paper's optimisation space), inclusive bounds.
DELTA_RANGES: Final[dict[str, tuple[float, float]]] = {
    "torso": (-0.3, 0.3),
    "shoulder": (0.0, 0.3),
    "bicep": (-0.05, 0.4),
    "elbow": (-0.05, 0.3),
    "forearm": (-0.2, 0.3),
    "wrist": (0.0, 0.2),
    "gripper": (-0.05, 0.2),
}

#: Link lengths of the human-expert design [m]. Link k runs from body k's origin to body k+1's origin
#: (the gripper from body ``gripper`` to site ``ee``) with all joints at zero.
BASE_LENGTHS: Final[dict[str, float]] = {
    "torso": 0.55,  # top of the base to the shoulder-pan axis (vertical)
    "shoulder": 0.10,  # pan axis to the shoulder-lift joint (lateral, to the robot's right)
    "bicep": 0.35,  # shoulder lift to the upper-arm roll joint
    "elbow": 0.10,  # upper-arm roll to the elbow flex joint
    "forearm": 0.32,  # elbow flex to the forearm roll joint
    "wrist": 0.08,  # forearm roll to the two-axis wrist (pitch + roll)
    "gripper": 0.14,  # wrist centre to the grasp point between the fingertips
}

#: Unit direction of each link in its parent frame with all joints at zero: the torso rises, the
#: shoulder reaches to the robot's right, the arm points forward.
LINK_DIRECTIONS: Final[dict[str, tuple[float, float, float]]] = {
    "torso": (0.0, 0.0, 1.0),
    "shoulder": (0.0, -1.0, 0.0),
    "bicep": (1.0, 0.0, 0.0),
    "elbow": (1.0, 0.0, 0.0),
    "forearm": (1.0, 0.0, 0.0),
    "wrist": (1.0, 0.0, 0.0),
    "gripper": (1.0, 0.0, 0.0),
}

#: Collision capsule radius of each link [m].
LINK_RADII: Final[dict[str, float]] = {
    "torso": 0.09,
    "shoulder": 0.055,
    "bicep": 0.05,
    "elbow": 0.045,
    "forearm": 0.04,
    "wrist": 0.035,
    "gripper": 0.03,
}

#: Material density of the links [kg/m^3]: an aluminium tube is about a quarter full.
LINK_DENSITY: Final[float] = 700.0

# ---------------------------------------------------------------------------- joints
#: Arm joints: (name, body that carries it, axis in that body's frame, (lower, upper) [rad]); the
#: ranges are those of common 7-DoF arms (Kinova Gen3: bend joints about ±2.4–2.6 rad).
ARM_JOINTS: Final[tuple[tuple[str, str, tuple[float, float, float], tuple[float, float]], ...]] = (
    ("shoulder_pan", "shoulder", (0.0, 0.0, 1.0), (-2.6, 2.6)),
    ("shoulder_lift", "bicep", (0.0, 1.0, 0.0), (-2.2, 2.2)),
    ("upper_arm_roll", "elbow", (1.0, 0.0, 0.0), (-2.8, 2.8)),
    ("elbow_flex", "forearm", (0.0, 1.0, 0.0), (-2.6, 2.6)),
    ("forearm_roll", "wrist", (1.0, 0.0, 0.0), (-2.8, 2.8)),
    ("wrist_pitch", "gripper", (0.0, 1.0, 0.0), (-2.3, 2.3)),
    ("wrist_roll", "gripper", (1.0, 0.0, 0.0), (-2.8, 2.8)),
)
ARM_JOINT_NAMES: Final[tuple[str, ...]] = tuple(j[0] for j in ARM_JOINTS)

#: Position-servo stiffness of each arm joint [N·m/rad], critically damped; gravity is compensated.
ARM_KP: Final[tuple[float, ...]] = (800.0, 800.0, 400.0, 400.0, 150.0, 150.0, 80.0)
#: Torque limit of each arm joint [N·m].
ARM_FORCE_LIMIT: Final[tuple[float, ...]] = (150.0, 150.0, 80.0, 80.0, 30.0, 30.0, 15.0)
#: Joint armature (reflected rotor inertia) [kg·m^2] and viscous damping [N·m·s/rad].
ARM_ARMATURE: Final[float] = 0.05
ARM_DAMPING: Final[float] = 1.0
#: Joint speed limit used by the IK controller [rad/s].
ARM_MAX_VELOCITY: Final[float] = 2.0

# ---------------------------------------------------------------------------- gripper
FINGER_MAX_OPENING: Final[float] = 0.045  # travel of each finger from closed [m]; aperture 2x this
FINGER_LENGTH: Final[float] = 0.06  # finger pad length along the approach axis [m]
FINGER_TIP_BEYOND_EE: Final[float] = 0.015  # fingertips reach this far past the grasp point [m]
FINGER_PAD_HALF: Final[tuple[float, float, float]] = (0.03, 0.006, 0.012)  # pad box half sizes [m]
PALM_HALF: Final[tuple[float, float, float]] = (0.012, 0.06, 0.02)  # palm box half sizes [m]
FINGER_KP: Final[float] = 400.0  # finger servo stiffness [N/m]
FINGER_FORCE_LIMIT: Final[float] = 20.0  # finger grip force limit [N]
FINGER_MASS: Final[float] = 0.05  # [kg]

# ---------------------------------------------------------------------------- base, torso, head
BASE_HALF: Final[tuple[float, float, float]] = (0.25, 0.22, 0.17)  # mobile base box [m]
TORSO_ORIGIN: Final[tuple[float, float, float]] = (-0.05, 0.0, 0.34)  # top of the base [m]
HEAD_ABOVE_SHOULDER: Final[float] = 0.24  # head centre above the shoulder-pan axis [m]
HEAD_RADIUS: Final[float] = 0.075  # [m]
#: Onboard camera: offset from the head centre [m], pitch below horizontal [rad], vertical fov [deg].
CAMERA_OFFSET: Final[tuple[float, float, float]] = (0.07, 0.0, 0.0)
CAMERA_PITCH: Final[float] = math.radians(50.0)
CAMERA_FOVY: Final[float] = 70.0
#: The camera mount as design variables (beyond the paper; docs/robot.md, "The camera as part of the
#: design"): deltas added to today's mount, in this order. Forward and up move the camera in the
#: head's frame [m] (x forward, z up); pitch tilts it further down [rad]. All zero is today's mount.
CAMERA_PARAMS: Final[tuple[str, ...]] = ("camera_forward", "camera_height", "camera_pitch")
CAMERA_RANGES: Final[dict[str, tuple[float, float]]] = {
    "camera_forward": (-0.06, 0.08),  # from the head's centre (0.01 m) to 0.15 m in front of it
    "camera_height": (-0.04, 0.16),  # from just below the head's centre to 0.16 m on a mast
    "camera_pitch": (math.radians(-25.0), math.radians(25.0)),  # 25°–75° below horizontal
}
CAMERA_UNITS: Final[dict[str, str]] = {
    "camera_forward": "m",
    "camera_height": "m",
    "camera_pitch": "rad",
}

# ---------------------------------------------------------------------------- scene
TABLE_HEIGHT: Final[float] = 0.45  # table top above the floor [m]
TABLE_X: Final[tuple[float, float]] = (0.30, 0.92)  # table extent along x [m]
TABLE_Y: Final[tuple[float, float]] = (-0.55, 0.55)  # table extent along y [m]
TABLE_THICKNESS: Final[float] = 0.04

#: Cabinets stand on the table at the back, opening towards the robot (-x). Outer size [m].
CABINET_SIZE: Final[tuple[float, float, float]] = (0.24, 0.24, 0.24)  # depth (x), width (y), height
CABINET_WALL: Final[float] = 0.012
CABINET_CENTERS_XY: Final[tuple[tuple[float, float], ...]] = ((0.70, 0.24), (0.70, -0.24))
CABINET_NAMES: Final[tuple[str, ...]] = ("left", "right")
DOOR_MAX_OPENING: Final[float] = 2.2  # [rad]
DOOR_DAMPING: Final[float] = 0.4  # [N·m·s/rad]
DOOR_FRICTIONLOSS: Final[float] = 0.15  # keeps an open door where it was left [N·m]

#: Placing: the gripper enters the cabinet pointing this far below horizontal [rad] (a high shoulder
#: reaches a level gripper in front of the cabinet only at the wrist's limit).
PLACE_TILT: Final[float] = 0.35

#: The graspable object: a cube [m, kg], placed in this region of the table (centre xy) [m].
OBJECT_HALF: Final[float] = 0.022
OBJECT_MASS: Final[float] = 0.1
OBJECT_X: Final[tuple[float, float]] = (0.38, 0.50)
OBJECT_Y: Final[tuple[float, float]] = (-0.20, 0.20)

#: Workspace of reach goals (goal position) [m]; the goal orientation is fixed: gripper pointing down.
REACH_GOAL_X: Final[tuple[float, float]] = (0.34, 0.52)
REACH_GOAL_Y: Final[tuple[float, float]] = (-0.25, 0.25)
REACH_GOAL_Z: Final[tuple[float, float]] = (TABLE_HEIGHT + 0.12, TABLE_HEIGHT + 0.40)
#: Reach: the start gripper points down, turned about the vertical by up to ± this [rad].
REACH_START_YAW: Final[float] = 0.5

#: Pick: the cube's yaw on the table, ± this [rad]; where the open hand starts, pointing down: its xy
#: offset from the cube's, ± this [m], its height above the table [m] and its turn about the vertical,
#: ± this [rad].
PICK_OBJECT_YAW: Final[float] = math.pi / 4
PICK_HOVER_XY: Final[float] = 0.04
PICK_HOVER_HEIGHT: Final[tuple[float, float]] = (0.10, 0.17)
PICK_START_YAW: Final[float] = 0.3

#: Place: the goal door's opening [rad]; where the arm holds the cube: x, y and height above the table [m].
PLACE_DOOR_OPEN: Final[tuple[float, float]] = (1.4, 1.7)
PLACE_HOLD_X: Final[tuple[float, float]] = (0.38, 0.48)
PLACE_HOLD_Y: Final[tuple[float, float]] = (-0.10, 0.10)
PLACE_HOLD_HEIGHT: Final[tuple[float, float]] = (0.16, 0.24)
#: Place: the holding gripper starts pointing down, turned about the vertical by up to ± this [rad].
PLACE_START_YAW: Final[float] = 0.3
#: Place: at the release pose the cube's bottom is this far above the cabinet's floor [m].
PLACE_CLEARANCE: Final[float] = 0.01
#: After a place (the close task's start): the ee this far in front of the cabinets' front face and
#: this high above the table, gripper pointing forward [m].
POST_PLACE_STANDOFF: Final[float] = 0.07
POST_PLACE_HEIGHT: Final[float] = 0.09
#: Close: the goal door's opening [rad]; the cube's and the hand's scatter about their spots [m].
CLOSE_DOOR_OPEN: Final[tuple[float, float]] = (1.2, 1.6)
CLOSE_SCATTER: Final[float] = 0.02

# ---------------------------------------------------------------------------- simulation
TIMESTEP: Final[float] = 0.002  # physics step [s]
CONTROL_HZ: Final[float] = 20.0  # policy / action rate [Hz]
N_SUBSTEPS: Final[int] = round(1.0 / (CONTROL_HZ * TIMESTEP))  # physics steps per env step
MAX_EPISODE_STEPS: Final[int] = 200
OVERVIEW_SIZE: Final[tuple[int, int]] = (
    480,
    640,
)  # (height, width) of render_mode="rgb_array" [px]

# ---------------------------------------------------------------------------- action
MAX_TRANSLATION_STEP: Final[float] = 0.04  # |dx|, |dy|, |dz| per env step [m] (0.8 m/s at 20 Hz)
MAX_ROTATION_STEP: Final[float] = 0.3  # rotation per env step [rad]; larger deltas are shortened

# ---------------------------------------------------------------------------- arm seeds
#: Seed configurations [rad] from which reset-time IK starts, in the order of ``ARM_JOINT_NAMES``:
#: (shoulder lift, elbow flex) pairs with the upper arm raised, so that every design starts clear of
#: the table and the cabinets; the wrist pitch completes the gripper pointing down or forward. IK runs
#: from each and the env keeps the solution nearest the pose with the most room to its joint limits.
ARM_SEED_BENDS: Final[tuple[tuple[float, float], ...]] = ((-1.2, 1.2), (-0.7, 2.0), (-1.5, 2.4))
ARM_SEED_PITCH: Final[dict[str, float]] = {"down": math.pi / 2, "forward": 0.0}
