"""Scripted experts: a sequence of end-effector waypoints, executed through the env's own IK.

An expert reads ground truth (the model, the simulator state, the IK's commanded pose) and outputs
actions in the env's action format, so a demonstration is exactly what a policy must output. Each step
it moves the commanded ee pose towards the active waypoint, capped per step, and advances when the
measured ee is within tolerance and the waypoint's hold time has passed. A waypoint that is not reached
in time is a failure, classified by :meth:`Expert._classify`.
"""

from __future__ import annotations

import abc
import dataclasses
from typing import TYPE_CHECKING, Any, Literal, cast

import mujoco
import numpy as np

from morphgym.errors import EnvConfigError
from morphgym.spatial import quat_angle, quat_conj, quat_mul, shorten_rotation

if TYPE_CHECKING:
    import gymnasium as gym

    from morphgym.env import MorphEnv

RotationSchedule = Literal["fast", "slerp"]
ROTATION_SCHEDULES: tuple[str, ...] = ("fast", "slerp")
FailureReason = Literal["unreachable", "ik_limit", "collision", "grasp_slip", "timeout"]
FAILURE_REASONS: tuple[str, ...] = ("unreachable", "ik_limit", "collision", "grasp_slip", "timeout")
STAY = 10**6  # hold time of a final waypoint: stay there until the episode ends


@dataclasses.dataclass
class Waypoint:
    """A target ee pose with the finger command to hold on the way.

    Attributes:
        pos: (3,) target ee position, world frame [m].
        quat: (4,) target ee orientation, wxyz.
        finger: finger command 0 (closed) … 1 (open).
        speed: largest ee displacement per step on the way [m].
        tol: position tolerance to count as reached [m].
        angle_tol: orientation tolerance [rad].
        hold: steps to stay once reached (e.g. while the fingers close).
        timeout: steps allowed to reach it before the expert declares a failure (and moves on).
        name: for the failure report.
    """

    pos: np.ndarray
    quat: np.ndarray
    finger: float
    speed: float = 0.03
    tol: float = 0.012
    angle_tol: float = 0.10
    hold: int = 0
    timeout: int = 60
    name: str = ""


@dataclasses.dataclass
class ExpertResult:
    """What became of the expert's plan: ``failure`` is None while nothing went wrong."""

    waypoint: int = 0
    failure: FailureReason | None = None
    failed_waypoint: str = ""


class Expert(abc.ABC):
    """Base of the four task experts. Use: ``reset(obs, info)`` after every ``env.reset``, then
    ``act(obs)`` each step."""

    rotation_speed = 0.15  # largest rotation per step [rad]
    # A patient expert (DAgger's labeller) never gives up on a waypoint: no timeout moves its
    # plan on, so the label keeps pointing at the waypoint the state has not reached (a policy
    # that drives may never reach it), and `follow` keeps the plan on the task's current state.
    patient = False
    # With "slerp", the turn per step is at least this share of the largest one, so that a pose
    # reached in position still turns (and a short approach does not turn at a crawl).
    slerp_floor = 0.2

    def __init__(self, env: gym.Env, rotation_schedule: RotationSchedule = "fast") -> None:
        if rotation_schedule not in ROTATION_SCHEDULES:
            raise EnvConfigError(
                f"rotation_schedule={rotation_schedule!r} is not one of {list(ROTATION_SCHEDULES)}"
            )
        self.rotation_schedule = rotation_schedule
        self.env = cast("MorphEnv", env.unwrapped)
        self.plan: list[Waypoint] = []
        self.result = ExpertResult()
        self._k = 0
        self._steps_on = 0
        self._held = 0

    @abc.abstractmethod
    def make_plan(self) -> list[Waypoint]:
        """The waypoints of this episode, from the ground truth right after reset."""

    def reset(self, obs: dict[str, Any] | None = None, info: dict[str, Any] | None = None) -> None:
        self.plan = self.make_plan()
        self.result = ExpertResult()
        self._k = self._steps_on = self._held = 0

    # ------------------------------------------------------------------ acting
    def act(self, obs: dict[str, Any] | None = None) -> np.ndarray:
        """The next action (8,) float32 in the env's format."""
        if self.patient:
            self.follow()
        wp = self.plan[min(self._k, len(self.plan) - 1)]
        reached = self.reached(wp)
        if self._k < len(self.plan):
            self._steps_on += 1
            self._held = self._held + 1 if reached else self._held
            if reached and self._held > wp.hold:
                self._advance()
            elif (
                not self.patient
                and self._held == 0
                and self._steps_on > wp.timeout
                and self.result.failure is None
            ):
                self.result.failure = self._classify(wp)
                self.result.failed_waypoint = wp.name
                self._advance()
        self.check_grasp()
        wp = self.plan[min(self._k, len(self.plan) - 1)]
        return self._action_towards(wp)

    def reached(self, wp: Waypoint) -> bool:
        """Whether the measured ee is within the waypoint's position and angle tolerances."""
        env = self.env
        ee_pos, ee_quat = env.scene.ee_pos(env.data), env.scene.ee_quat(env.data)
        return bool(
            np.linalg.norm(wp.pos - ee_pos) < wp.tol and quat_angle(ee_quat, wp.quat) < wp.angle_tol
        )

    def label(self) -> np.ndarray:
        """The action (8,) towards the active waypoint from the current state, without advancing
        the plan or its counters: the expert's answer at a state it did not itself reach (DAgger,
        ``magic perturb``). Call it after the controller was reset to the measured arm."""
        return self._action_towards(self.plan[min(self._k, len(self.plan) - 1)])

    def _advance(self) -> None:
        self._k += 1
        self._steps_on = self._held = 0
        self.result.waypoint = self._k

    def _action_towards(self, wp: Waypoint) -> np.ndarray:
        cmd = self.env.controller.commanded_ee_pose()
        delta = wp.pos - cmd.translation()
        dist = float(np.linalg.norm(delta))
        if dist > wp.speed:
            delta *= wp.speed / dist
        cmd_quat = cmd.rotation().wxyz
        rot = quat_mul(wp.quat, quat_conj(cmd_quat))
        rot = rot if rot[0] >= 0 else -rot
        max_turn = self.rotation_speed
        if self.rotation_schedule == "slerp" and dist > wp.speed:
            # Orientation progresses with translation, as a planner interpolates (slerps) it
            # along the path: this step's share of the remaining turn is its share of the
            # remaining distance, so the turn is spread over the approach.
            angle = 2.0 * float(np.arccos(np.clip(rot[0], -1.0, 1.0)))
            share = max(wp.speed / dist, self.slerp_floor)
            max_turn = min(self.rotation_speed, share * angle)
        rot = shorten_rotation(rot, max_turn)
        return np.concatenate([delta, rot, [wp.finger]]).astype(np.float32)

    def follow(self) -> None:  # noqa: B027 - an optional hook, empty by default
        """Patient only, before each action: bring the plan up to the task's current state (pick:
        the cube where it lies now, and a lost grasp approached again)."""

    def check_grasp(self) -> None:  # noqa: B027 - an optional hook, empty by default
        """Hook for grasping experts: flag a dropped object."""

    # ------------------------------------------------------------------ failure analysis
    def _classify(self, wp: Waypoint) -> FailureReason:
        env = self.env
        if not self.within_reach(wp.pos):
            return "unreachable"
        q = env.data.qpos[env.scene.arm_qpos]
        lo, hi = env.controller.arm_lower, env.controller.arm_upper
        if np.any(q < lo + 0.03) or np.any(q > hi - 0.03):
            return "ik_limit"
        if self._arm_near_obstacle():
            return "collision"
        return "timeout"

    def within_reach(self, point: np.ndarray) -> bool:
        """Whether ``point`` lies within the arm's reach from its shoulder-lift joint."""
        env = self.env
        shoulder = env.data.xpos[env.model.body("bicep").id]
        lengths = env.morph.lengths()
        reach = sum(lengths[k] for k in ("bicep", "elbow", "forearm", "wrist", "gripper"))
        return bool(np.linalg.norm(point - shoulder) < reach - 0.01)

    def _arm_near_obstacle(self, margin: float = 0.01) -> bool:
        """Whether an arm geom is within ``margin`` of the table, a cabinet or the robot body."""
        env = self.env
        for limit in env.controller.limits:
            pairs = getattr(limit, "geom_id_pairs", None)
            if pairs is None:
                continue
            fromto = np.zeros(6)
            for g1, g2 in pairs:
                if mujoco.mj_geomDistance(env.model, env.data, g1, g2, margin, fromto) < margin:
                    return True
        return False
